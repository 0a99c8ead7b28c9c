# Parameters of the planner node (msg_docs/planner.md). SI units, angles in rad.
# python -m assembler_ros.nodes.planner --ros-args --params-file config/planner.yaml
# The robot (geometry, limits, masses, f_max, actuator limits) comes from
# config/assembler.yaml (assembler_config: "" = the packaged one).
planner:
  ros__parameters:
    assembler_config: ""          # robot description file; fixed while the node runs
    payload:
      mass: 5.0                   # kg at the end effector (overrides assembler.payload.mass)
      point: [0.0, 0.0, 0.0]      # m, end-effector frame (overrides assembler.payload.point)
      source: configured          # or measured: plan with the state node's identified payload (/state/payload_estimate)
    method: auto                  # plan_trajectory: naive | trust | auto (naive, trust region if naive is not good)
    enforce_force_max: false      # plan_pose: |leg force| <= f_max as an OPT constraint
    opt:
      starts: 1                   # plan_pose: OPT starts (same-SP, reflected, SIK, random)
      max_iterations: 2500        # plan_pose: IPOPT iterations over all refinement runs
    trust:                        # plan_trajectory, trust region (paper Table 3 settings)
      eps_pos: 0.1                # m, per-step plate translation bound
      eps_rot: 0.5235987755982988 # rad (30 deg), per-step plate rotation bound
      lambda_force: 0.04          # force weight, (0, 1]
      lambda_avg: 0.05            # average-force weight, >= 0
      max_steps: 100              # step problems per attempt
      path_force_tol: 1.0         # N: every dense waypoint within the endpoints' max |force| + this
      step_headroom: 5.0          # N: each step's max |force| held this far below the endpoints' max
    waypoint_spacing: 0.005       # m, largest leg motion between waypoints
    scene_file: ""                # obstacles and ground (msg_docs/scene.md); "" none: no collision check
    clearance_min: 0.0            # m: with a scene, the least distance kept between any two bodies
    lock_tolerance: 0.001         # m: a locked leg measured this far from its held length at most
    measured_pose_timeout: 0.5    # s: an older state/plates message is not the current pose
    diagnostics_period: 1.0       # s between status reports on /diagnostics
