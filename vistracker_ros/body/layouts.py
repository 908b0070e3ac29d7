"""2D keypoint layouts (COCO-17, OpenPose BODY_25, MediaPipe-33) and the joint set.

Every body model regresses one bank of named surface keypoints; a layout is a list of
bank entries, or of midpoints of two entries (OpenPose's neck and mid-hip).
"""
from __future__ import annotations

import numpy as np

__all__ = ["MAIN_JOINTS", "LAYOUTS", "BANK", "convert_keypoints", "layout_matrix", "layout_names", "side_swap"]

# The posed joints, SMPL's body joints without the toes and the hand ends (held at rest).
MAIN_JOINTS: tuple[str, ...] = (
    "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)

# The keypoint bank every body model provides, in this order.
BANK: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_big_toe", "right_big_toe", "left_small_toe", "right_small_toe", "left_heel", "right_heel",
    "left_eye_inner", "left_eye_outer", "right_eye_inner", "right_eye_outer",
    "mouth_left", "mouth_right",
    "left_pinky", "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb",
)

_COCO17 = BANK[:17]

_BODY25 = (
    "nose", ("left_shoulder", "right_shoulder"), "right_shoulder", "right_elbow", "right_wrist",
    "left_shoulder", "left_elbow", "left_wrist", ("left_hip", "right_hip"), "right_hip", "right_knee",
    "right_ankle", "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear",
    "left_ear", "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe",
    "right_heel",
)

_MEDIAPIPE33 = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_big_toe", "right_big_toe",
)

LAYOUTS: dict[str, tuple] = {"coco17": _COCO17, "body25": _BODY25, "mediapipe33": _MEDIAPIPE33}

_BODY25_NAMES = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow",
    "left_wrist", "mid_hip", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee",
    "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear", "left_big_toe", "left_small_toe",
    "left_heel", "right_big_toe", "right_small_toe", "right_heel",
)
_MEDIAPIPE33_NAMES = _MEDIAPIPE33[:31] + ("left_foot_index", "right_foot_index")


def layout_names(layout: str) -> tuple[str, ...]:
    """The keypoint names of a layout in its own order and spelling."""
    if layout == "body25":
        return _BODY25_NAMES
    if layout == "mediapipe33":
        return _MEDIAPIPE33_NAMES
    if layout == "coco17":
        return _COCO17
    raise KeyError(f"unknown keypoint layout {layout!r}; known: {', '.join(LAYOUTS)}")


def layout_matrix(layout: str) -> np.ndarray:
    """(K_layout, K_bank) float32 weights that turn bank keypoints into the layout's."""
    if layout not in LAYOUTS:
        raise KeyError(f"unknown keypoint layout {layout!r}; known: {', '.join(LAYOUTS)}")
    entries = LAYOUTS[layout]
    out = np.zeros((len(entries), len(BANK)), np.float32)
    for k, entry in enumerate(entries):
        names = entry if isinstance(entry, tuple) else (entry,)
        for name in names:
            out[k, BANK.index(name)] += 1.0 / len(names)
    return out


def convert_keypoints(keypoints: np.ndarray, source: str, target: str) -> np.ndarray:
    """(..., K_source, 3) x, y, confidence in layout ``source`` → (..., K_target, 3) in ``target``.

    Both layouts are entries of the bank: a target keypoint is the source's entry of the same
    name, or the mean of the source entries it is the midpoint of (OpenPose's neck from
    MediaPipe's shoulders) with the lower of their confidences; one the source lacks (BODY_25's
    small toes in MediaPipe) gets confidence 0."""
    kp = np.asarray(keypoints, np.float64)
    src = [e if isinstance(e, tuple) else (e,) for e in LAYOUTS[source]]
    if kp.shape[-2:] != (len(src), 3):
        raise ValueError(f"{source} keypoints have shape {kp.shape}, expected (..., {len(src)}, 3)")
    out = np.zeros(kp.shape[:-2] + (len(LAYOUTS[target]), 3))
    for k, entry in enumerate(LAYOUTS[target]):
        names = entry if isinstance(entry, tuple) else (entry,)
        if names in src:
            idx = [src.index(names)]
        elif all((n,) in src for n in names):
            idx = [src.index((n,)) for n in names]
        else:
            continue
        out[..., k, :2] = kp[..., idx, :2].mean(-2)
        out[..., k, 2] = kp[..., idx, 2].min(-1)
    return out


def side_swap(names) -> np.ndarray:
    """(N,) index of each name's other side ('left_knee' ↔ 'right_knee'); a name without a
    side keeps its own index. What a left/right flip of an image does to the names."""
    names = list(names)
    swap = np.arange(len(names))
    for i, n in enumerate(names):
        for a, b in (("left", "right"), ("right", "left")):
            if n.startswith(a):
                swap[i] = names.index(b + n[len(a):])
    return swap
