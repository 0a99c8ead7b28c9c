"""Hardware-in-the-loop simulator of the leg bus: 24 actuators and load cells on CAN.

python-can only (no rclpy): it runs beside the driver in one process on python-can's
virtual bus (tests, the benchmark), or as its own process (``assembler_ros.nodes.sim``)
on any bus both ends share (SocketCAN ``vcan0`` on Linux).
"""
