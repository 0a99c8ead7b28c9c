# Parameters of the state node (msg_docs/state.md). SI units.
# python -m assembler_ros.nodes.state --ros-args --params-file config/state.yaml
# The robot comes from config/assembler.yaml (assembler_config: "" = the packaged one).
state:
  ros__parameters:
    assembler_config: ""          # robot description file; fixed while the node runs
    payload:
      mass: 5.0                   # kg at the end effector: the model forces (overrides assembler.payload.mass)
      point: [0.0, 0.0, 0.0]      # m, end-effector frame (overrides assembler.payload.point)
    force_warn: 25.0              # N: max |load cell - model| above this is WARN
    force_error: 75.0             # N: and above this ERROR
    diagnostics_period: 1.0       # s between /diagnostics reports when no level changes
    markers_period: 0.1           # s, at least this between RViz marker publications
