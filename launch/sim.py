#!/usr/bin/env python3
"""Start the simulated Assembler: leg_driver with its simulator process on the
ipc bus (assembler_ros.sim.ipc_bus), state, planner.

    python3 launch/sim.py [--config-dir DIR] [--assembler-config FILE] [--channel CH]

Ctrl-C stops every node cleanly; the leg driver's safe stop holds the legs
(assembler_ros/launch.py, msg_docs/stack.md "Launch scripts").
"""

from assembler_ros.launch import run_script

run_script("sim")
