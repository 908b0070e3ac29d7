"""Keypoints that look like a real 2D detector's (OpenPose BODY_25) output.

From the exact projections of the body model's BODY_25 keypoints, with the rendered depth
and surface ids of the frame:
- Gaussian pixel noise whose σ grows with the distance to the camera and with motion blur
  (the keypoint's image speed);
- joints hidden behind the object or behind the body itself get a low confidence (or 0)
  and more noise; joints outside the image get 0;
- a small rate of gross outliers and of left/right swaps.
"""
from __future__ import annotations

import numpy as np

from vistracker_ros.body.layouts import layout_names, side_swap
from vistracker_ros.data.render import ID_BODY, ID_OBJECT

__all__ = ["DetectorNoise"]


class DetectorNoise:
    """Noise model; all rates per keypoint per frame unless stated."""

    def __init__(self, sigma_px: float = 1.5, sigma_per_m: float = 0.9, blur: float = 0.12,
                 outlier_rate: float = 0.01, swap_rate: float = 0.01, self_margin_m: float = 0.12,
                 layout: str = "body25") -> None:
        self.flip = side_swap(layout_names(layout))  # a left/right swap's keypoint order
        self.sigma_px = sigma_px
        self.sigma_per_m = sigma_per_m
        self.blur = blur
        self.outlier_rate = outlier_rate
        self.swap_rate = swap_rate       # per frame: the left and right limbs trade places
        self.self_margin_m = self_margin_m

    def occlusion(self, uv: np.ndarray, z: np.ndarray, depth: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """(K,) 0 visible, 1 behind the object, 2 behind the body, 3 outside the image."""
        h, w = ids.shape
        out = np.zeros(len(uv), np.int64)
        px = np.rint(uv).astype(np.int64)
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h) & (z > 0)
        out[~inside] = 3
        idx = np.flatnonzero(inside)
        sid = ids[px[idx, 1], px[idx, 0]]
        d = depth[px[idx, 1], px[idx, 0]]
        out[idx[(sid == ID_OBJECT) & (d < z[idx])]] = 1
        out[idx[(sid == ID_BODY) & (d < z[idx] - self.self_margin_m)]] = 2
        return out

    def __call__(self, rng: np.random.Generator, uv: np.ndarray, z: np.ndarray, speed_px: np.ndarray,
                 depth: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detections (K, 3) (x, y, confidence) and the clean ground truth (K, 3) (conf 1 or 0).

        uv: (K, 2) exact pixels; z: (K,) camera depth, metres; speed_px: (K,) pixels/frame;
        depth, ids: the rendered frame's depth (metres) and surface ids, for the occlusions.
        """
        occ = self.occlusion(uv, z, depth, ids)
        gt = np.concatenate([uv, (occ != 3)[:, None].astype(np.float64)], 1)
        return self.detect(rng, uv, z, speed_px, occ), gt

    def detect(self, rng: np.random.Generator, uv: np.ndarray, z: np.ndarray, speed_px: np.ndarray,
               occ: np.ndarray) -> np.ndarray:
        """Detections (K, 3) from exact pixels and known occlusions ((K,) codes of ``occlusion``)."""
        k = len(uv)
        sigma = self.sigma_px + self.sigma_per_m * np.maximum(z, 0) + self.blur * speed_px
        sigma = sigma * np.where(occ == 0, 1.0, 2.5)
        det = uv + rng.normal(0, 1, (k, 2)) * sigma[:, None]
        conf = np.clip(rng.normal(0.85, 0.07, k) - 0.02 * self.blur * speed_px, 0.3, 1.0)
        hidden = (occ == 1) | (occ == 2)
        dropped = hidden & (rng.random(k) < 0.5)
        conf = np.where(hidden, rng.uniform(0.05, 0.35, k), conf)
        outlier = rng.random(k) < self.outlier_rate
        scale = np.ptp(uv[occ != 3], axis=0).max() if (occ != 3).sum() > 1 else 50.0
        det[outlier] += rng.normal(0, 0.3 * scale, (outlier.sum(), 2))
        conf[outlier] = rng.uniform(0.1, 0.6, outlier.sum())
        if rng.random() < self.swap_rate:
            det, conf = det[self.flip], conf[self.flip]
        conf[dropped | (occ == 3)] = 0.0
        det[conf == 0] = 0.0
        return np.concatenate([det, conf[:, None]], 1)
