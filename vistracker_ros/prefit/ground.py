"""The floor as a constraint on SMPL-T's depth (beyond the paper).

A static camera sees one floor plane, and in nearly every frame at least one foot stands
on it (walking, carrying, pushing; a seated body's feet may hang, see ``seated``). Each
frame's depth from its keypoints alone is noisy, so its feet scatter above and below that
plane along their viewing rays; a plane fitted robustly to the lowest foot point of all
frames, and a term that keeps each frame's lowest foot on it, make the depths agree with
each other.
"""
from __future__ import annotations

import numpy as np
import trimesh

from vistracker_ros.body.layouts import layout_names

__all__ = ["FOOT_KEYPOINTS", "SEATED_THIGH_DEGREES", "fit_ground_plane", "foot_indices", "lowest_feet", "seated"]

FOOT_KEYPOINTS = ("left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel")


def foot_indices(layout: str) -> list[int]:
    names = layout_names(layout)
    return [names.index(n) for n in FOOT_KEYPOINTS if n in names]


# A thigh raised this far from straight down is near level: the body sits. The data engine's
# crouches (lifting, pushing) raise the lower thigh by at most 40°, its seated bodies by 83–88°.
SEATED_THIGH_DEGREES = 60.0


def seated(keypoints: np.ndarray, up: np.ndarray, layout: str) -> np.ndarray:
    """(T, K, 3) keypoints of ``layout`` (metres) → (T,) True where both thighs are near level.

    A seated body's weight is on the seat, and on a high one its feet hang above the floor,
    where the floor term would pull them down and the frame too far (the data engine's
    high seats hold the feet 14 cm up)."""
    names = layout_names(layout)
    raised = []
    for side in ("left", "right"):
        thigh = keypoints[:, names.index(f"{side}_knee")] - keypoints[:, names.index(f"{side}_hip")]
        down = -(thigh @ np.asarray(up, float)) / np.maximum(np.linalg.norm(thigh, axis=-1), 1e-9)
        raised.append(np.degrees(np.arccos(np.clip(down, -1.0, 1.0))))
    return np.minimum(*raised) > SEATED_THIGH_DEGREES


def lowest_feet(feet: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(T, K, 3) foot keypoints (m, camera frame) → (T, 3) the lowest of each frame along ``up``."""
    heights = feet @ np.asarray(up, float)
    return feet[np.arange(len(feet)), heights.argmin(1)]


def fit_ground_plane(feet: np.ndarray, threshold: float = 0.05, trials: int = 200, seed: int = 0,
                     min_spread: float = 0.15) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC over the frames' lowest foot points: (T, K, 3) → (unit normal pointing up (3,),
    offset c with n·x = c on the floor, (T,) inlier mask). No library here fits a plane
    robustly (trimesh's plane_fit is the least-squares refit on the inliers).

    "Up" starts as the camera's −y (OpenCV: y points down) and is re-estimated with the plane.
    Raises ValueError where no plane is found or where the inliers spread less than
    ``min_spread`` metres (standard deviation) along the floor's narrower direction: feet
    along one line (a walk towards the camera, a person standing in one place) leave the
    plane's tilt about that line to the noise, and a tilted floor would pull the depth of
    every frame that leaves the line.
    """
    rng = np.random.default_rng(seed)
    up = np.array([0.0, -1.0, 0.0])
    best = None
    for _ in range(2):  # the lowest foot depends on "up", which the plane refines
        pts = lowest_feet(feet, up)
        best_count, best_mask = -1, None
        for _ in range(trials):
            a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
            n = np.cross(b - a, c - a)
            if np.linalg.norm(n) < 1e-9:
                continue
            n /= np.linalg.norm(n)
            if abs(n @ up) < 0.7:  # a floor, not a wall
                continue
            mask = np.abs((pts - a) @ n) < threshold
            if mask.sum() > best_count:
                best_count, best_mask = int(mask.sum()), mask
        if best_mask is None or best_count < 3:
            break
        centre, normal = trimesh.points.plane_fit(pts[best_mask])
        normal = normal if normal @ up > 0 else -normal
        best = (normal, float(normal @ centre), best_mask)
        up = normal
    if best is None:
        raise ValueError("no floor plane found among the feet")
    normal, _, mask = best
    along = pts[mask] - pts[mask].mean(0)
    along -= (along @ normal)[:, None] * normal
    spread = np.sqrt(np.linalg.eigvalsh(np.cov(along.T, bias=True))[1])  # [0] is the normal's, ~0
    if spread < min_spread:
        raise ValueError(f"the feet spread {spread:.2f} m across the floor, under {min_spread} m: "
                         "the plane's tilt is not determined")
    return best
