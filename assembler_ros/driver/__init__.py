"""The leg driver's control logic: python-can, no rclpy, so it is testable without ROS.

``config`` (settings), ``trajectory`` (validation and interpolation), ``setpoints`` (the
guard and the braking ramp), ``measurements`` (what the legs report, and its age),
``safety`` (the fault monitor), ``cycle_timing`` (cycle statistics) and ``control`` (the
control-loop thread that ties them to the bus).
"""
