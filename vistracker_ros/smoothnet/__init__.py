"""SmoothNet (Zeng et al. 2022): a temporal MLP that smooths pose sequences channel by channel."""
from vistracker_ros.smoothnet.model import (
    SMOOTHNET_BODY_PATH,
    SMOOTHNET_OBJECT_PATH,
    SmoothNet,
    body_channels,
    load_smoothnet,
    smooth_body,
    smooth_rotations,
    smooth_sequence,
)

__all__ = ["SMOOTHNET_BODY_PATH", "SMOOTHNET_OBJECT_PATH", "SmoothNet", "body_channels", "load_smoothnet",
           "smooth_body", "smooth_rotations", "smooth_sequence"]
