# Parameters of the state node (msg_docs/state.md). SI units.
# python -m assembler_ros.nodes.state --ros-args --params-file config/state.yaml
# The robot comes from config/assembler.yaml (assembler_config: "" = the packaged one).
state:
  ros__parameters:
    assembler_config: ""          # robot description file; fixed while the node runs
    payload:
      mass: 5.0                   # kg at the end effector: the model forces (overrides assembler.payload.mass)
      point: [0.0, 0.0, 0.0]      # m, end-effector frame (overrides assembler.payload.point)
      source: configured          # or measured: the model carries this node's identified payload (~/payload_estimate)
    force_warn: 25.0              # N: max |load cell - model| above this is WARN
    force_error: 75.0             # N: and above this ERROR
    diagnostics_period: 1.0       # s between /diagnostics reports when no level changes
    markers_period: 0.1           # s, at least this between RViz marker publications
    still_tol: 5.0e-06            # m: still while no leg moves more than this between joint states
    calibration_file: ""          # load-cell offsets, loaded at start, written by each calibration; "" = none
    calibration:
      samples: 100                # readings a load-cell calibration averages
    monitor:
      noise_std: 0.2              # N, one reading's noise until a calibration measures each leg's (the simulator's)
      threshold_sigma: 6.0        # a residual over this many noise std disagrees (1.2 N at 0.2 N)
      hold_time: 0.3              # s of disagreeing before a leg is flagged WARN
      error_sigma: 100.0          # flagged and over this many noise std: ERROR (20 N at 0.2 N)
      error_time: 5.0             # s flagged before ERROR
      drift_rate: 0.5             # N/s: a steeper residual slope is a drift
      drift_window: 2.0           # s, at most this of the flagged run is fitted for the slope
      stuck_time: 1.0             # s without any change of a reading: stuck
    contact:
      enabled: true               # stop the leg driver on a contact (/leg_driver/stop_request)
      force_threshold: 20.0       # N from the end effector's force at rest (a 30 N push: 10 N margin, noise 0.5 N)
      hold_time: 0.03             # s over it, from the last joint state under it (2 joint states at 50 Hz)
      still_time: 0.3             # s at rest the reference force averages
    identification:
      settle: 0.5                 # s dropped at the start of each held pose
      min_hold: 1.5               # s of readings after the settle for a held pose to count
