"""ROS 2 nodes: thin rclpy shells (messages <-> numpy) around the driver and the simulator."""
