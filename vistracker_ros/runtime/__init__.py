"""The ROS-free side of the runtime: frames and their checks, synchronisation, queues, statistics."""
from vistracker_ros.runtime.frames import BoundedQueue, Frame, FrameError, validate_frame
from vistracker_ros.runtime.stage import AFTER_STOP, Dropped, OnlineStage, StageRunner
from vistracker_ros.runtime.stats import StageStats
from vistracker_ros.runtime.sync import ApproximateSync, Group, PoseJoin

__all__ = ["AFTER_STOP", "ApproximateSync", "BoundedQueue", "Dropped", "Frame", "FrameError", "Group", "OnlineStage", "PoseJoin",
           "StageRunner", "StageStats", "validate_frame"]
