"""The floor under the SMPL-T bodies: a cue for SIF-Net's object depth and the joint
optimisation's support term (both beyond the paper).

The paper's field knows the object only relative to the body. An object that stands or lies
on the floor beside the person (a box put down, a chair, a stool walked up to) is then placed
along its pixels' rays by appearance alone: on the test split such frames were 30–96 cm off
along the ray, against 6–15 cm for an object in the hands. The ray through the object mask's
lowest pixel meets the floor within about a centimetre of the object's surface there, so the
network is given each query point's height above the floor (``FloorPlane.heights``).

The floor comes from the SMPL-T bodies themselves: the prefit sets their feet on it, so the
plane is found again from their lowest foot vertices (``prefit.ground.find_floor``: with the
camera's pitch known only its height, else a RANSAC plane for a camera without roll). The
same function serves training (the conditioning bodies of a sequence) and test time (the
bodies seen so far, ``FloorTracker``). Where no plane is found, SIF-Net is told so and
answers as without the cue. The joint optimisation's object stage reads the same plane
(``object_stage.ObjectStageConfig.w_floor``): an object no one holds rests on the floor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vistracker_ros.body import PART_NAMES
from vistracker_ros.prefit.ground import find_floor

__all__ = ["FloorPlane", "FloorTracker", "body_floor", "foot_vertices"]

FOOT_PARTS = ("left_foot", "right_foot")
MIN_FRAMES = 10    # bodies before a floor is fitted (a third of a second at 30 frames/s)


@dataclass(frozen=True)
class FloorPlane:
    """normal (3,) unit, pointing up, camera frame; offset: n·x = offset on the floor (metres)."""

    normal: np.ndarray
    offset: float

    def heights(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points → (...) metres above the floor."""
        return points @ self.normal - self.offset

    def as_array(self) -> np.ndarray:
        """(5,) float32: the normal, the offset and 1 for a known floor (``model.FrameFeatures.floor``'s
        row; ``model.NO_FLOOR`` where none is known)."""
        return np.array([*self.normal, self.offset, 1.0], np.float32)

    def ray_depths(self, rays: np.ndarray) -> np.ndarray:
        """(N, 3) ray directions from the camera (z = 1) → (N,) depth z where each meets the
        floor; inf where it runs level or upwards."""
        dot = rays @ self.normal
        with np.errstate(divide="ignore"):
            z = np.where(dot < -1e-6, self.offset / np.where(dot < -1e-6, dot, 1.0), np.inf)
        return z


def foot_vertices(vertex_parts: np.ndarray) -> np.ndarray:
    """Indices of the vertices on the feet, from each vertex's part (V,) (``PART_NAMES``
    indices: a body model's ``vertex_parts``; 132 of the 'fitting' topology)."""
    return np.flatnonzero(np.isin(np.asarray(vertex_parts), [PART_NAMES.index(p) for p in FOOT_PARTS]))


def body_floor(feet: np.ndarray, pitch_deg: float | None = None, min_frames: int = MIN_FRAMES) -> FloorPlane | None:
    """The floor under (T, F, 3) foot vertices of T bodies (metres, camera frame); None where
    none is found (fewer than ``min_frames``, feet that never leave one spot with the pitch unknown)."""
    if len(feet) < min_frames:
        return None
    try:
        normal, offset, _ = find_floor(feet, level=True, pitch_deg=pitch_deg)
    except ValueError:
        return None
    return FloorPlane(np.asarray(normal, np.float64), float(offset))


class FloorTracker:
    """The floor under the bodies seen so far, refitted every ``every`` bodies (online: what a
    frame's SIF-Net query or the joint optimisation's window may know). ``feet``: the indices
    of the foot vertices (``foot_vertices``); ``pitch_deg``: the camera's pitch where known, else None."""

    def __init__(self, feet: np.ndarray, pitch_deg: float | None = None, every: int = 10, keep: int = 600) -> None:
        self.index = np.asarray(feet)
        self.pitch_deg, self.every, self.keep = pitch_deg, every, keep
        self.feet: list[np.ndarray] = []
        self.plane: FloorPlane | None = None
        self._since = 0

    def add(self, vertices: np.ndarray) -> FloorPlane | None:
        """(V, 3) one body's posed vertices → the floor as known now."""
        self.feet.append(np.asarray(vertices, np.float64)[self.index])
        del self.feet[:-self.keep]
        self._since += 1
        if self.plane is None or self._since >= self.every:
            self._since = 0
            self.plane = body_floor(np.stack(self.feet), self.pitch_deg) or self.plane
        return self.plane
