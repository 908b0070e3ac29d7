"""Pinhole camera intrinsics and projection (OpenCV optical frame: x right, y down, z forward)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["CameraIntrinsics", "KINECT_K1", "project", "silhouette"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """fx, fy, cx, cy in pixels for an image of width × height pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    def scaled(self, width: int, height: int) -> "CameraIntrinsics":
        """The same camera for an image resized to width × height."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)

    @staticmethod
    def from_fov(fov_deg: float, width: int, height: int) -> "CameraIntrinsics":
        """A pinhole with square pixels and the principal point at the centre, whose image spans
        ``fov_deg`` degrees horizontally."""
        if not 0 < fov_deg < 180:
            raise ValueError(f"a horizontal field of view of {fov_deg}° is not one a pinhole camera has (0–180)")
        f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
        return CameraIntrinsics(f, f, (width - 1) / 2, (height - 1) / 2, width, height)

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}

    @staticmethod
    def from_dict(d: dict) -> "CameraIntrinsics":
        return CameraIntrinsics(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]),
                                int(d["width"]), int(d["height"]))


# BEHAVE's Kinect camera 1 colour intrinsics at 2048 × 1536.
KINECT_K1 = CameraIntrinsics(fx=979.784, fy=979.840, cx=1018.952, cy=779.486, width=2048, height=1536)


def project(points, intrinsics: CameraIntrinsics, min_depth: float = 1e-3):
    """Pixel coordinates of camera-frame points: (..., 3) metres → (..., 2) pixels.

    Works on numpy arrays and torch tensors (differentiably); depth is clamped at
    ``min_depth`` so points behind the camera do not divide by zero.
    """
    if isinstance(points, torch.Tensor):
        z = points[..., 2:3].clamp(min=min_depth)
    else:
        z = np.maximum(points[..., 2:3], min_depth)
    uv = points[..., :2] / z
    scale = (intrinsics.fx, intrinsics.fy)
    offset = (intrinsics.cx, intrinsics.cy)
    if isinstance(points, torch.Tensor):
        return uv * uv.new_tensor(scale) + uv.new_tensor(offset)
    return uv * np.asarray(scale) + np.asarray(offset)


def silhouette(vertices: np.ndarray, faces: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W) bool: the pixels a mesh ((V, 3) metres in the camera frame, (F, 3) faces) covers
    in the image of ``intrinsics``; all False if a vertex is behind the camera. Face by face:
    cv2.fillPoly on a list of triangles applies the even-odd rule, so overlapping ones would cancel."""
    import cv2

    drawn = np.zeros((intrinsics.height, intrinsics.width), np.uint8)
    vertices = np.asarray(vertices, np.float64)
    if (vertices[:, 2] <= 1e-3).any():
        return drawn.astype(bool)
    uv = np.round(np.asarray(project(vertices, intrinsics)) * 16).astype(np.int32)
    for tri in np.asarray(faces):
        cv2.fillConvexPoly(drawn, uv[tri], 1, shift=4)
    return drawn.astype(bool)
