"""The ROS-free side of the runtime: frames and their checks, synchronisation, queues, statistics."""
from vistracker_ros.runtime.frames import BoundedQueue, Frame, FrameError, validate_frame
from vistracker_ros.runtime.stats import StageStats
from vistracker_ros.runtime.sync import ApproximateSync, Group

__all__ = ["ApproximateSync", "BoundedQueue", "Frame", "FrameError", "Group", "StageStats", "validate_frame"]
