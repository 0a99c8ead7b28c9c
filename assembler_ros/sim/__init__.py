"""Hardware-in-the-loop simulator of the leg bus: 24 actuators and load cells on CAN.

python-can only (no rclpy): it runs in a process of its own (``sim.process``, what
``leg_driver`` starts with ``simulate``) on the ``ipc`` bus between processes
(``sim.ipc_bus``), beside the driver in one process on python-can's virtual bus (tests that
reach into it, ``bench driver``), or as a node (``assembler_ros.nodes.sim``) on any bus both
ends share (``ipc``, SocketCAN ``vcan0``).
"""
