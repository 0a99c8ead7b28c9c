"""The CAN boundary of the leg bus: the DBC protocol, raw <-> SI units, bus-load arithmetic.

python-can and cantools only; no rclpy. Everything above this package is SI (m, N, s).
"""
