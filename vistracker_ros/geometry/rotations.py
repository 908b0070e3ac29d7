"""Rotation encodings and temporal differences shared by the networks and the fits."""
from __future__ import annotations

import numpy as np
import roma
import torch

__all__ = ["from_rot6d", "nearest_rotation", "rot6d", "second_difference"]


def rot6d(rotations: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 6): their first two columns (Zhou et al. 2019)."""
    r = np.asarray(rotations)
    return r[..., :, :2].reshape(*r.shape[:-2], 6)


def from_rot6d(six: torch.Tensor) -> torch.Tensor:
    """(..., 6) → (..., 3, 3) by Gram–Schmidt on the two columns."""
    return roma.special_gramschmidt(six.reshape(*six.shape[:-1], 3, 2))


def nearest_rotation(m: torch.Tensor) -> torch.Tensor:
    """One (3, 3) matrix → the rotation nearest it (Frobenius; roma's ``special_procrustes``) by
    numpy's SVD: roma's costs 1 ms a call on a single matrix (its solvers are for batches),
    numpy's 0.06 ms, and SIF-Net's rotation pooling calls it 16 times a frame. No gradient."""
    u, _, vt = np.linalg.svd(m.detach().double().numpy())
    u[:, -1] *= np.sign(np.linalg.det(u @ vt))
    return torch.from_numpy(u @ vt).to(m.dtype)


def second_difference(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """x[i] − 2·x[i+1] + x[i+2] along ``dim``: the acceleration the paper's smoothness terms use."""
    n = x.shape[dim]
    return x.narrow(dim, 0, n - 2) - 2 * x.narrow(dim, 1, n - 2) + x.narrow(dim, 2, n - 2)
