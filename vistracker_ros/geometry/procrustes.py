"""Similarity Procrustes alignment (Umeyama 1991) with the reflection fix.

Written here because scipy's ``orthogonal_procrustes`` and ``Rotation.align_vectors`` fit
no scale, and the paper's protocol fits one similarity on stacked human and object
vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Similarity", "umeyama"]


@dataclass(frozen=True)
class Similarity:
    """x ↦ scale · R x + t."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) → (..., 3)."""
        return self.scale * points @ self.rotation.T + self.translation


def umeyama(source: np.ndarray, target: np.ndarray) -> Similarity:
    """The similarity minimising Σ‖s·R·source_i + t − target_i‖² over (N, 3) correspondences."""
    source = np.asarray(source, np.float64)
    target = np.asarray(target, np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"umeyama needs two (N, 3) arrays of equal shape, got {source.shape} and {target.shape}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    xs, xt = source - mu_s, target - mu_t
    cov = xt.T @ xs / len(source)
    u, sigma, vt = np.linalg.svd(cov)
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:  # a reflection is no rotation
        d[2] = -1.0
    rotation = u @ np.diag(d) @ vt
    var_s = (xs ** 2).sum() / len(source)
    scale = float((sigma * d).sum() / var_s) if var_s > 0 else 1.0
    translation = mu_t - scale * rotation @ mu_s
    return Similarity(scale, rotation, translation)
