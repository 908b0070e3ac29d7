"""The floor as a constraint on SMPL-T's depth (beyond the paper).

A static camera sees one floor plane, and in nearly every frame at least one foot stands
on it (walking, carrying, pushing; a seated body's feet may hang, see ``seated``). Each
frame's depth from its keypoints alone is noisy, so its feet scatter above and below that
plane along their viewing rays; a plane fitted robustly to the lowest foot point of all
frames, and a term that keeps each frame's lowest foot on it, make the depths agree with
each other. The plane is fitted to the frames whose body stands upright (a crouch's depth is
the keypoints' worst), for a level camera unless told otherwise (``PrefitConfig.level_camera``).

Where the camera's height above the floor is known (``PrefitConfig.camera_height``: a robot's
TF, a tape measure), the fitted plane also fixes the monocular scale: the keypoints give the
body only up to one scale about the camera, and the fitted floor lies that much too far
(``floor_scale``).
"""
from __future__ import annotations

import numpy as np
import trimesh

from vistracker_ros.body.layouts import layout_names

__all__ = ["FOOT_KEYPOINTS", "SEATED_THIGH_DEGREES", "TORSO_DEGREES", "find_floor", "fit_ground_plane", "floor_normal",
           "floor_scale", "foot_indices", "foot_keypoint_height",
           "lowest_feet", "seated", "torso_directions"]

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


def torso_directions(keypoints: np.ndarray, layout: str) -> np.ndarray:
    """(T, K, 3) keypoints of ``layout`` → (T, 3) unit vectors from the hips' midpoint to the
    shoulders' (both layouts have them)."""
    names = layout_names(layout)
    mid = lambda a, b: (keypoints[:, names.index(a)] + keypoints[:, names.index(b)]) / 2
    torso = mid("left_shoulder", "right_shoulder") - mid("left_hip", "right_hip")
    return torso / np.maximum(np.linalg.norm(torso, axis=-1, keepdims=True), 1e-9)


# A frame places the floor only where its torso stands within this of the floor's normal: the
# keypoints' depth is worst in a crouch or a lean (test001's push, fitted 12–23 % too far for
# 150 frames, outnumbered its upright frames and tilted the plane 23° without this; the walking
# bodies' torsos lie within 4° of the true normal at the median).
TORSO_DEGREES = 20.0


def lowest_feet(feet: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(T, K, 3) foot keypoints (m, camera frame) → (T, 3) the lowest of each frame along ``up``."""
    heights = feet @ np.asarray(up, float)
    return feet[np.arange(len(feet)), heights.argmin(1)]


def floor_scale(offset: float, camera_height: float, keypoint_height: float = 0.0) -> float:
    """The factor k that takes a body fitted with its feet's plane at ``offset`` (n·x = offset,
    ``find_floor``'s, metres in the fit's world) to a camera ``camera_height`` metres above the
    floor. A monocular fit is right up to one scale about the camera (a short person fitted at
    the mean height stands as much farther away, and their floor lies as much lower): the
    fitted floor's distance from the camera is that scale times the true height. The plane runs
    through the lowest foot keypoints, ``keypoint_height`` above the fitted body's soles
    (``foot_keypoint_height``: 1.5 cm, 2 % of a camera 0.7 m up)."""
    distance = abs(float(offset)) + float(keypoint_height)
    if distance < 1e-3:
        raise ValueError(f"the floor's plane passes through the camera (offset {offset} m)")
    return float(camera_height) / distance


def foot_keypoint_height(model, shape, layout: str) -> float:
    """Metres from the soles of ``model``'s body of ``shape`` ((S,) tensor) standing at rest up
    to its lowest foot keypoint of ``layout`` (the body frame's y is up)."""
    import torch

    from vistracker_ros.body import BodyParams

    rest = model.rest_params(1)
    with torch.no_grad():
        out = model(BodyParams(rest.global_orient, rest.body_pose, rest.transl, torch.as_tensor(shape)[None]))
        feet = model.keypoints(out, layout)[0, foot_indices(layout), 1]
    return float(feet.min() - out.vertices[0, :, 1].min())


def floor_normal(pitch_deg: float) -> np.ndarray:
    """(3,) the floor's up normal in the camera frame (OpenCV: x right, y down, z forward) of a
    camera without roll whose optical axis points ``pitch_deg`` degrees below the horizon."""
    p = np.radians(pitch_deg)
    return np.array([0.0, -np.cos(p), -np.sin(p)])


def find_floor(feet: np.ndarray, torso: np.ndarray | None = None, level: bool = True,
               pitch_deg: float | None = None, threshold: float = 0.05) -> tuple[np.ndarray, float, np.ndarray]:
    """The floor's plane under (T, K, 3) feet (m, camera frame): (unit up normal (3,), offset c
    with n·x = c on the floor, (T,) inlier frames). ``pitch_deg`` known (a robot's TF): the
    normal is ``floor_normal``'s and only the offset is fitted, to the frames whose lowest foot
    lies within ``threshold`` of their median (and whose torso stands upright, where ``torso``
    is given); feet that stay in one spot then place it too. Unknown: ``fit_ground_plane``.
    Fitting the normal costs the scale most: a tilt of 1° moves the floor under feet 3 m away by
    5 cm (on the test split the fitted floor gave the scale within 0.3–12 %, the true normal
    within 1.5 %). Raises ValueError where no plane is found."""
    if pitch_deg is None:
        return fit_ground_plane(feet, threshold=threshold, level=level, torso=torso)
    normal = floor_normal(pitch_deg)
    heights = lowest_feet(feet, normal) @ normal
    upright = np.ones(len(heights), bool) if torso is None else torso @ normal > np.cos(np.radians(TORSO_DEGREES))
    if upright.sum() < 3:
        raise ValueError("fewer than 3 frames stand upright: no floor under their feet")
    offset = float(np.median(heights[upright]))
    for _ in range(2):  # the inliers' mean, robust to a frame whose depth is off
        inliers = upright & (np.abs(heights - offset) < threshold)
        if inliers.sum() < 3:
            raise ValueError("fewer than 3 frames agree on the floor's height")
        offset = float(heights[inliers].mean())
    return normal, offset, inliers


def fit_ground_plane(feet: np.ndarray, threshold: float = 0.05, trials: int = 200, seed: int = 0,
                     min_spread: float = 0.15, level: bool = True,
                     torso: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC over the frames' lowest foot points: (T, K, 3) → (unit normal pointing up (3,),
    offset c with n·x = c on the floor, (T,) inlier mask). No library here fits a plane
    robustly (trimesh's plane_fit is the least-squares refit on the inliers).

    "Up" starts as the camera's −y (OpenCV: y points down) and is re-estimated with the plane.
    ``torso``: (T, 3) the frames' torso directions (``torso_directions``); a frame is then an
    inlier only where its torso stands within TORSO_DEGREES of the plane's normal.
    ``level``: the camera's x axis is level (no roll: a tripod, a robot's head), so the normal
    lies in the camera's y–z plane and only the pitch and the height are fitted. Then a walk
    along one line places the floor unless the line itself runs level across the image, and
    frames whose depths are off together cannot roll the plane towards them (test001: a push
    fitted 12–23 % too far for 150 frames rolled the free plane 23° about the walking line).
    Raises ValueError where no plane is found or where the inliers spread less than
    ``min_spread`` metres (standard deviation) along the floor in a direction the fit needs:
    the floor's narrower direction for a free plane, its direction across x for a level one.
    Feet along such a line leave the plane's tilt about it to the noise, and a tilted floor
    would pull the depth of every frame that leaves the line.
    """
    rng = np.random.default_rng(seed)
    up = np.array([0.0, -1.0, 0.0])
    best = None
    for _ in range(2):  # the lowest foot depends on "up", which the plane refines
        pts = lowest_feet(feet, up)
        best_count, best_mask = -1, None
        for _ in range(trials):
            if level:  # the normal is perpendicular to the camera's x axis and to b − a
                a, b = pts[rng.choice(len(pts), 2, replace=False)]
                n = np.array([0.0, a[2] - b[2], b[1] - a[1]])
            else:
                a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
                n = np.cross(b - a, c - a)
            if np.linalg.norm(n) < 1e-9:
                continue
            n /= np.linalg.norm(n)
            if abs(n @ up) < 0.7:  # a floor, not a wall
                continue
            mask = np.abs((pts - a) @ n) < threshold
            if torso is not None:
                mask &= torso @ n > np.cos(np.radians(TORSO_DEGREES))
            if mask.sum() > best_count:
                best_count, best_mask = int(mask.sum()), mask
        if best_mask is None or best_count < 3:
            break
        if level:  # the least-squares line of the inliers seen along x (trimesh fits in 3D only)
            yz = pts[best_mask][:, 1:]
            centre = np.concatenate([[0.0], yz.mean(0)])
            normal = np.concatenate([[0.0], np.linalg.eigh(np.cov(yz.T, bias=True))[1][:, 0]])
        else:
            centre, normal = trimesh.points.plane_fit(pts[best_mask])
        normal = normal if normal @ up > 0 else -normal
        best = (normal, float(normal @ centre), best_mask)
        up = normal
    if best is None:
        raise ValueError("no floor plane found among the feet")
    normal, _, mask = best
    along = pts[mask] - pts[mask].mean(0)
    along -= (along @ normal)[:, None] * normal
    if level:  # along the floor across the camera's x axis: what sets the pitch
        spread = float(np.std(along @ np.cross([1.0, 0.0, 0.0], normal)))
    else:
        spread = np.sqrt(np.linalg.eigvalsh(np.cov(along.T, bias=True))[1])  # [0] is the normal's, ~0
    if spread < min_spread:
        raise ValueError(f"the feet spread {spread:.2f} m across the floor, under {min_spread} m: "
                         "the plane's tilt is not determined")
    return best
