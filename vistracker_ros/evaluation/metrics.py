"""The paper's metrics: area-sampled Chamfer distance, vertex-to-vertex and acceleration errors."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["SurfaceSampler", "chamfer_cm", "v2v_cm", "acceleration_error_cm", "mask_height", "mask_iou"]


class SurfaceSampler:
    """Area-uniform samples on a triangle mesh, reproducible from a seed.

    The random numbers depend only on (seed, n), and each mesh turns them into points
    through its own area distribution, so two identical meshes give identical samples
    (Chamfer exactly 0) while a similarity transform of a mesh transforms its samples.
    """

    def __init__(self, faces: np.ndarray, n: int = 10_000) -> None:
        self.faces = np.asarray(faces, np.int64)
        self.n = n

    def sample(self, vertices: np.ndarray, seed: int) -> np.ndarray:
        """(V, 3) → (n, 3) points on the surface."""
        rng = np.random.default_rng(seed)
        u, r1, r2 = rng.random(self.n), rng.random(self.n), rng.random(self.n)
        tri = vertices[self.faces]  # (F, 3, 3)
        areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        cdf = np.cumsum(areas)
        face = np.minimum(np.searchsorted(cdf, u * cdf[-1], side="right"), len(areas) - 1)
        s = np.sqrt(r1)[:, None]
        a, b, c = tri[face, 0], tri[face, 1], tri[face, 2]
        return (1 - s) * a + s * (1 - r2[:, None]) * b + s * r2[:, None] * c


def chamfer_cm(points_a: np.ndarray, points_b: np.ndarray, tree_b: cKDTree | None = None) -> float:
    """100 · (mean_a min_b ‖a−b‖ + mean_b min_a ‖a−b‖): both directions summed, cm from metres."""
    tree_b = cKDTree(points_b) if tree_b is None else tree_b
    d_ab, _ = tree_b.query(points_a, workers=-1)
    d_ba, _ = cKDTree(points_a).query(points_b, workers=-1)
    return float(100.0 * (d_ab.mean() + d_ba.mean()))


def v2v_cm(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean vertex-to-vertex distance of corresponding (V, 3) vertices, cm."""
    return float(100.0 * np.linalg.norm(pred - gt, axis=-1).mean())


def acceleration_error_cm(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per-frame acceleration error of (T, V, 3) vertex tracks, cm per frame².

    Acceleration is the second difference x[i-1] − 2x[i] + x[i+1]; the error of inner
    frame i is the mean over vertices of ‖a_pred − a_gt‖. Returns (T − 2,).
    """
    if len(pred) < 3:
        return np.zeros(0)
    acc_p = pred[:-2] - 2 * pred[1:-1] + pred[2:]
    acc_g = gt[:-2] - 2 * gt[1:-1] + gt[2:]
    return 100.0 * np.linalg.norm(acc_p - acc_g, axis=-1).mean(axis=-1)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H, W) bool masks (0 when both are empty)."""
    return float((a & b).sum() / max((a | b).sum(), 1))


def mask_height(mask: np.ndarray) -> float:
    """Rows (px) a (H, W) bool mask spans, top to bottom (NaN when empty): the person's height
    in the image, by which 2D keypoint errors are measured."""
    ys = np.nonzero(mask.any(1))[0]
    return float(ys.max() - ys.min() + 1) if len(ys) else float("nan")
