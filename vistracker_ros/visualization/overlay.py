"""Shaded mesh overlays drawn with OpenCV (painter's algorithm, no GL context needed)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vistracker_ros.geometry import CameraIntrinsics, project

__all__ = ["MeshLayer", "draw_meshes"]


@dataclass
class MeshLayer:
    """Camera-frame vertices (V, 3) in metres, faces (F, 3), a BGR colour."""

    vertices: np.ndarray
    faces: np.ndarray
    colour: tuple[int, int, int]


def draw_meshes(image: np.ndarray, layers: list[MeshLayer], intrinsics: CameraIntrinsics,
                alpha: float = 0.7) -> np.ndarray:
    """Blend the layers' shaded faces over a BGR uint8 image; faces are drawn far to near."""
    canvas = image.copy()
    polys, shades, depths, colours = [], [], [], []
    for layer in layers:
        tri = layer.vertices[layer.faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        centres = tri.mean(axis=1)
        view = -centres / np.linalg.norm(centres, axis=1, keepdims=True)
        lit = np.einsum("fd,fd->f", normals, view) / (np.linalg.norm(normals, axis=1) + 1e-12)
        keep = (centres[:, 2] > 0.05) & (lit > 0)  # in front of the camera, facing it
        polys.append(project(tri[keep], intrinsics))
        shades.append(0.35 + 0.65 * lit[keep])
        depths.append(centres[keep, 2])
        colours.append(np.repeat(np.asarray(layer.colour, float)[None], keep.sum(), axis=0))
    if not polys:
        return canvas
    polys, shades = np.concatenate(polys), np.concatenate(shades)
    depths, colours = np.concatenate(depths), np.concatenate(colours)
    drawn = np.zeros(image.shape[:2], np.uint8)
    for f in np.argsort(-depths):
        pts = np.round(polys[f] * 4).astype(np.int32)  # 2 bits of sub-pixel precision
        colour = tuple(float(c) for c in colours[f] * shades[f])
        cv2.fillConvexPoly(canvas, pts, colour, lineType=cv2.LINE_AA, shift=2)
        cv2.fillConvexPoly(drawn, pts, 255, shift=2)
    mask = drawn[..., None] > 0
    return np.where(mask, (alpha * canvas + (1 - alpha) * image).astype(np.uint8), image)
