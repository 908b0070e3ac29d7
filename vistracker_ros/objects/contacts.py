"""Contacts between a posed body and a posed object: which body vertices touch which surface points.

The paper reads contacts off its final meshes (Sec. 3.5: body points whose object distance
is small, paired with the object points nearest them, by body part). This is that test on
any body and object pose, measured or estimated; the data engine labels its ground truth
with it, and the runtime publishes it for the tracked poses.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vistracker_ros.body.parts import PART_NAMES
from vistracker_ros.objects.surface import SurfaceDistance

__all__ = ["CONTACT_M", "Contacts", "find_contacts", "part_names"]

CONTACT_M = 0.02          # a body vertex within 2 cm of the object surface is in contact


def part_names(parts: np.ndarray) -> list[str]:
    """(N,) PART_NAMES indices → the body parts among them, sorted."""
    return sorted({PART_NAMES[p] for p in np.unique(parts)})


@dataclass
class Contacts:
    """N contacts in the frame of the inputs (the camera's), metres.

    body_points (N, 3), object_points (N, 3): each touching body vertex and the object surface
    point nearest it; parts (N,): index into PART_NAMES of the vertex's body part;
    distances (N,): signed distance of the vertex to the surface (negative inside);
    signed (V,): that distance for every body vertex (+inf far from the object), for
    interpenetration checks.
    """

    body_points: np.ndarray
    object_points: np.ndarray
    parts: np.ndarray
    distances: np.ndarray
    signed: np.ndarray

    def __len__(self) -> int:
        return len(self.parts)

    def part_names(self) -> list[str]:
        """The body parts in contact, sorted."""
        return part_names(self.parts)


def find_contacts(vertices: np.ndarray, vertex_parts: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
                  surface: SurfaceDistance, distance: float = CONTACT_M) -> Contacts:
    """Body vertices (V, 3) within ``distance`` of the object's surface.

    vertex_parts: (V,) PART_NAMES indices; rotation (3, 3), translation (3,): the object pose
    (v = R · v_template + t) in the vertices' frame; ``surface``: the template's distances.
    """
    vertices = np.asarray(vertices, np.float64)
    r, t = np.asarray(rotation, np.float64), np.asarray(translation, np.float64)
    local = (vertices - t) @ r                      # into the template frame
    signed = surface.signed(local, margin=max(0.05, 2 * distance))
    touching = np.flatnonzero(np.abs(signed) < distance)
    _, nearest, _ = surface.closest(local[touching]) if len(touching) else (None, np.zeros((0, 3)), None)
    return Contacts(body_points=vertices[touching], object_points=np.asarray(nearest) @ r.T + t,
                    parts=np.asarray(vertex_parts)[touching].astype(np.int64), distances=signed[touching],
                    signed=signed)
