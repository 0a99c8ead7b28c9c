# Parameters of the leg_driver node (msg_docs/leg_driver.md). SI units.
# ros2 run assembler_ros leg_driver --ros-args --params-file config/leg_driver.yaml
# The robot's leg limits come from config/assembler.yaml (assembler_config: "" = the
# packaged one): leg.length_min/max, leg.velocity_max, leg.acceleration_max (stop ramp),
# and leg.force_max as the load-cell limit.
leg_driver:
  ros__parameters:
    interface: virtual        # python-can interface: socketcan on the robot
    channel: assembler        # can0 on the robot
    bitrate: 1000000          # bit/s of the bus (set on the interface: ip link set can0 type can bitrate 1000000)
    rate_hz: 100.0            # Hz, control loop; refused if the worst-case bus load exceeds max_bus_load
    max_bus_load: 0.7         # share of the bitrate
    start_tolerance: 0.001    # m, first trajectory point vs measured lengths
    path_tolerance: 0.005     # m, measured vs commanded while executing
    goal_tolerance: 0.0001    # m, measured vs final point for success
    command_timeout: 1.0      # s, for all 24 actuators to confirm an enable
    trajectory_duration_max: 600.0  # s, longest trajectory accepted
    trajectory_points_max: 2000     # most points a trajectory may have
    thread_priority: 50       # SCHED_FIFO priority of the control thread; 0 = normal scheduling
    assembler_config: ""      # robot description file; "" = packaged config/assembler.yaml
    publish_rate_hz: 50.0     # Hz, joint_states and setpoints publishing; 1 .. rate_hz
    diagnostics_period: 1.0   # s between periodic /diagnostics (plus one on every change); 0.01 .. 3600
    simulate: false           # start the simulator in a process of its own, on the ipc bus (interface virtual only)
    simulate_stuck_legs: ""   # with simulate: fault injection, e.g. "sp1_leg3": held stuck (set at run time)
    simulate_stuck_fault: overcurrent  # with simulate: the fault the stuck ones report ("" none)
    simulate_spiked_legs: ""  # with simulate: fault injection, load cells that read simulate_spike_force extra (set at run time)
    simulate_spike_force: 0.0 # N
    simulate_external_force: [0.0, 0.0, 0.0]        # N, base frame, with simulate: a push on plate simulate_external_force_plate (set at run time)
    simulate_external_force_plate: 4                # 1..4, 4 the end effector
    simulate_external_force_point: [0.0, 0.0, 0.0]  # m, in that plate's frame
    simulate_payload_mass: 5.0          # kg, with simulate: the payload the simulated robot really carries (the description's by default)
    simulate_payload_point: [0.0, 0.0, 0.0]  # m, with simulate: where it acts, end-effector frame
