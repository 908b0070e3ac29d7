"""vistracker_ros: visibility-aware human-object interaction tracking for ROS 2."""
