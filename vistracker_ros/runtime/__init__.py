"""The ROS-free side of the runtime: synchronisation and per-stage statistics."""
from vistracker_ros.runtime.stats import StageStats
from vistracker_ros.runtime.sync import ApproximateSync, Group

__all__ = ["ApproximateSync", "Group", "StageStats"]
