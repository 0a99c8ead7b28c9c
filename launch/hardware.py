#!/usr/bin/env python3
"""Start the real Assembler: leg_driver on SocketCAN can0
(bring it up first: ip link set can0 up type can bitrate 1000000), state, planner.

    python3 launch/hardware.py [--config-dir DIR] [--assembler-config FILE] [--channel CH]

Ctrl-C stops every node cleanly; the leg driver's safe stop holds the legs
(assembler_ros/launch.py, msg_docs/stack.md "Launch scripts").
"""

from assembler_ros.launch import run_script

run_script("hardware")
