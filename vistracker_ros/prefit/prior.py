"""A pose prior for the body model in use: a Gaussian over joint axis-angles plus joint limits.

No data-learned prior ships for Anny (SMPL has VPoser/GMM priors learned on AMASS), so
the Gaussian is learned from the data engine's training poses (`vistracker train prior`),
and per-component limits, widened from the training range, keep joints out of poses the
Gaussian's tails would still allow (knees bending backwards).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["PosePrior", "PRIOR_PATH", "learn_prior"]

PRIOR_PATH = Path(__file__).with_name("data") / "pose_prior_anny.npz"


@dataclass
class PosePrior:
    """mean (D,), precision (D, D), lower/upper (D,) over the flattened (J, 3) body pose."""

    mean: np.ndarray
    precision: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @staticmethod
    def load(path: str | Path = PRIOR_PATH) -> "PosePrior":
        with np.load(path) as f:
            return PosePrior(f["mean"], f["precision"], f["lower"], f["upper"])

    def save(self, path: str | Path = PRIOR_PATH) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, mean=self.mean, precision=self.precision, lower=self.lower, upper=self.upper)

    def __call__(self, body_pose: torch.Tensor) -> torch.Tensor:
        """(B,) prior energy of (B, J, 3) poses: Mahalanobis² / D plus squared limit violations."""
        x = body_pose.reshape(body_pose.shape[0], -1)
        mean = x.new_tensor(self.mean)
        d = x - mean
        maha = torch.einsum("bi,ij,bj->b", d, x.new_tensor(self.precision), d) / x.shape[1]
        over = torch.relu(x - x.new_tensor(self.upper)) + torch.relu(x.new_tensor(self.lower) - x)
        return maha + 100.0 * (over ** 2).sum(1)


def learn_prior(poses: np.ndarray, shrink: float = 0.05, margin: float = 0.3) -> PosePrior:
    """Fit the prior to (N, J, 3) poses; ``shrink`` regularises the covariance towards its diagonal."""
    x = poses.reshape(len(poses), -1).astype(np.float64)
    mean = x.mean(0)
    cov = np.cov(x, rowvar=False)
    cov = (1 - shrink) * cov + shrink * np.diag(np.diag(cov)) + 1e-4 * np.eye(len(mean))
    lo, hi = np.percentile(x, 0.5, axis=0), np.percentile(x, 99.5, axis=0)
    return PosePrior(mean.astype(np.float32), np.linalg.inv(cov).astype(np.float32),
                     (lo - margin).astype(np.float32), (hi + margin).astype(np.float32))
