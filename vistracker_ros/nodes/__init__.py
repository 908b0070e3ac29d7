"""Thin rclpy nodes over the ROS-free core: they translate messages and call the stages."""
