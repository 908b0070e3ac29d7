"""HVOP-Net (paper Sec. 3.4): object rotation under occlusion from human motion and visibility."""
from vistracker_ros.hvop.infill import (
    OCCLUDED_BELOW,
    HeadingSlerpInfill,
    HVOPInfill,
    Infiller,
    ObjectTrack,
    RawInput,
    SlerpInfill,
    SmoothNetInfill,
    slerp_fill,
)
from vistracker_ros.hvop.model import HVOP_PATH, HVOPNet, load_hvop
from vistracker_ros.hvop.sequences import PoseSequence, load_split

__all__ = ["HeadingSlerpInfill", "HVOP_PATH", "HVOPInfill", "HVOPNet", "Infiller", "OCCLUDED_BELOW", "ObjectTrack", "PoseSequence",
           "RawInput", "SlerpInfill", "SmoothNetInfill", "load_hvop", "load_split", "slerp_fill"]
