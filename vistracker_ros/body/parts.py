"""The 14 VisTracker body parts (CHORE's order), and which skinning bone belongs to which.

As in CHORE, "forearm" is the hand, "midarm" the segment from elbow to wrist and
"upperarm" the segment from shoulder to elbow.
"""
from __future__ import annotations

__all__ = ["PART_NAMES", "anny_bone_part", "SMPL_JOINT_PARTS"]

PART_NAMES: tuple[str, ...] = (
    "head", "left_foot", "left_forearm", "left_leg", "left_midarm", "left_upperarm",
    "right_foot", "right_forearm", "right_leg", "right_midarm", "right_upperarm",
    "torso", "upper_left_leg", "upper_right_leg",
)


def anny_bone_part(bone: str) -> str:
    """The body part of an Anny bone label such as 'lowerarm02.L' or 'toe3-1.R'."""
    base, _, side = bone.partition(".")
    sided = {"L": "left_", "R": "right_"}.get(side, "")
    if base.startswith(("neck", "head", "eye", "jaw", "tongue")):
        return "head"
    if base.startswith(("root", "pelvis", "spine", "clavicle", "breast")):
        return "torso"
    if base.startswith(("shoulder", "upperarm")):
        return sided + "upperarm"
    if base.startswith("lowerarm"):
        return sided + "midarm"
    if base.startswith(("wrist", "finger", "metacarpal", "thumb", "hand")):
        return sided + "forearm"
    if base.startswith("upperleg"):
        return "upper_" + sided + "leg"
    if base.startswith("lowerleg"):
        return sided + "leg"
    if base.startswith(("foot", "toe")):
        return sided + "foot"
    raise KeyError(f"no body part for Anny bone {bone!r}")


# SMPL's 24 kinematic joints (smplx order) → part of the vertices they skin most.
SMPL_JOINT_PARTS: tuple[str, ...] = (
    "torso", "upper_left_leg", "upper_right_leg", "torso", "left_leg", "right_leg", "torso",
    "left_foot", "right_foot", "torso", "left_foot", "right_foot", "head", "torso", "torso", "head",
    "left_upperarm", "right_upperarm", "left_midarm", "right_midarm", "left_forearm", "right_forearm",
    "left_forearm", "right_forearm",
)
