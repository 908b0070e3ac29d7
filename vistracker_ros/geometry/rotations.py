"""Rotation encodings and temporal differences shared by the networks and the fits."""
from __future__ import annotations

import numpy as np
import roma
import torch

__all__ = ["from_rot6d", "rot6d", "second_difference"]


def rot6d(rotations: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 6): their first two columns (Zhou et al. 2019)."""
    r = np.asarray(rotations)
    return r[..., :, :2].reshape(*r.shape[:-2], 6)


def from_rot6d(six: torch.Tensor) -> torch.Tensor:
    """(..., 6) → (..., 3, 3) by Gram–Schmidt on the two columns."""
    return roma.special_gramschmidt(six.reshape(*six.shape[:-1], 3, 2))


def second_difference(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """x[i] − 2·x[i+1] + x[i+2] along ``dim``: the acceleration the paper's smoothness terms use."""
    n = x.shape[dim]
    return x.narrow(dim, 0, n - 2) - 2 * x.narrow(dim, 1, n - 2) + x.narrow(dim, 2, n - 2)
