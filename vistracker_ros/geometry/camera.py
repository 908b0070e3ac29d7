"""Pinhole camera intrinsics and projection (OpenCV optical frame: x right, y down, z forward)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["CameraIntrinsics", "KINECT_K1", "fill_triangles", "project", "silhouette"]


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


def fill_triangles(points: np.ndarray, faces: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixels whose centres lie in any of the triangles ``faces`` (F, 3) of
    ``points`` (V, 2) in pixel coordinates (x, y); pixel (row i, column j) has its centre at
    (j + 0.5, i + 0.5), as OpenGL's rasteriser and the renderer's masks have.

    By hand because OpenCV's fillConvexPoly also fills every pixel an edge touches: a chair's
    silhouette drawn at 5 mm came out 9 % too large (a keyboard's 15 %), and its depth from
    the area 4 % too far. A scanline fill, vectorised: each triangle's span on each row of
    pixel centres it crosses, summed into a difference array along the rows."""
    h, w = shape
    tri = np.asarray(points, np.float64)[np.asarray(faces)]            # (F, 3, 2)
    edge1, edge2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    tri = tri[np.abs(edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0]) > 1e-12]   # no zero-area ones
    y0 = np.clip(np.ceil(tri[..., 1].min(1) - 0.5), 0, h).astype(np.int64)
    y1 = np.clip(np.floor(tri[..., 1].max(1) - 0.5), -1, h - 1).astype(np.int64)
    rows_per = np.maximum(y1 - y0 + 1, 0)
    face = np.repeat(np.arange(len(tri)), rows_per)
    row = y0[face] + np.arange(len(face)) - np.repeat(np.cumsum(rows_per) - rows_per, rows_per)
    yc = row + 0.5
    xl, xr = np.full(len(face), np.inf), np.full(len(face), -np.inf)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        p, q = tri[face, a], tri[face, b]
        crosses = (np.minimum(p[:, 1], q[:, 1]) <= yc) & (yc <= np.maximum(p[:, 1], q[:, 1])) & (p[:, 1] != q[:, 1])
        t = np.where(crosses, (yc - p[:, 1]) / np.where(crosses, q[:, 1] - p[:, 1], 1.0), 0.0)
        x = p[:, 0] + t * (q[:, 0] - p[:, 0])
        xl = np.where(crosses, np.minimum(xl, x), xl)
        xr = np.where(crosses, np.maximum(xr, x), xr)
    j0 = np.clip(np.ceil(xl - 0.5), 0, w).astype(np.int64)
    j1 = np.clip(np.floor(xr - 0.5), -1, w - 1).astype(np.int64)
    keep = np.isfinite(xl) & (j0 <= j1)
    row, j0, j1 = row[keep], j0[keep], j1[keep]
    diff = (np.bincount(row * (w + 1) + j0, minlength=h * (w + 1))
            - np.bincount(row * (w + 1) + j1 + 1, minlength=h * (w + 1))).reshape(h, w + 1)
    return np.cumsum(diff[:, :w], axis=1) > 0


def silhouette(vertices: np.ndarray, faces: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W) bool: the pixels a mesh ((V, 3) metres in the camera frame, (F, 3) faces) covers
    in the image of ``intrinsics`` (``fill_triangles``' rule); all False if a vertex is behind
    the camera."""
    vertices = np.asarray(vertices, np.float64)
    if (vertices[:, 2] <= 1e-3).any():
        return np.zeros((intrinsics.height, intrinsics.width), bool)
    return fill_triangles(np.asarray(project(vertices, intrinsics)), faces, (intrinsics.height, intrinsics.width))
