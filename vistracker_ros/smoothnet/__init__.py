"""SmoothNet (Zeng et al. 2022): a temporal MLP that smooths pose sequences channel by channel."""
from vistracker_ros.smoothnet.model import (
    SMOOTHNET_OBJECT_PATH,
    SmoothNet,
    load_smoothnet,
    smooth_rotations,
    smooth_sequence,
)

__all__ = ["SMOOTHNET_OBJECT_PATH", "SmoothNet", "load_smoothnet", "smooth_rotations", "smooth_sequence"]
