"""The visibility-aware joint optimisation (paper Sec. 3.5, Eq. 2–5): SIF-Net's fields, HVOP-Net's
rotations and the masks → the final body, object and contacts."""
from vistracker_ros.joint_optimisation.evidence import FrameEvidence
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig, fit_object

__all__ = ["FrameEvidence", "ObjectStageConfig", "fit_object"]
