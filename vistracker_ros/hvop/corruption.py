"""Object rotations corrupted like a per-frame predictor's: the inputs of the HVOP-Net benchmark.

A single-image predictor (SIF-Net) is accurate when the object is visible and degrades
as it disappears. Consecutive video frames are nearly the same image, so its errors are
correlated in time rather than white: a slowly drifting bias on top of jitter, and, when
the object is nearly hidden, a plainly wrong answer (40–180° off) that persists while the
occlusion lasts. White noise alone would let any temporal filter average it away, which
is not what happens to real predictions under occlusion (paper Sec. 4.3).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

__all__ = ["noise_deg", "corrupt_rotations"]

# Standard deviations of the jitter and of the drifting bias: (fully visible, added when hidden), degrees.
JITTER_DEG = (1.5, 12.0)
BIAS_DEG = (2.0, 25.0)
BIAS_FRAMES = 15.0  # correlation time of the bias
# Below this visibility a predictor may lock onto a wrong rotation.
WRONG_BELOW = 0.3
WRONG_ENTER_PROB = 0.15  # per frame, fully hidden; falls linearly to 0 at WRONG_BELOW
WRONG_LEAVE_PROB = 0.02  # per frame while still below WRONG_BELOW
WRONG_SWITCH_PROB = 0.02  # per frame: another wrong answer


def noise_deg(visibility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jitter and bias standard deviations (degrees) for visibility in [0, 1]."""
    hidden = (1.0 - np.clip(np.asarray(visibility, float), 0.0, 1.0)) ** 2
    return JITTER_DEG[0] + JITTER_DEG[1] * hidden, BIAS_DEG[0] + BIAS_DEG[1] * hidden


def _correlated(rng: np.random.Generator, t: int, frames: float) -> np.ndarray:
    """(t, 3) Gaussian noise with unit standard deviation and correlation time ``frames``."""
    pad = int(4 * frames)
    z = gaussian_filter1d(rng.normal(size=(t + 2 * pad, 3)), frames, axis=0)[pad:pad + t]
    return z / np.sqrt(1.0 / (2.0 * np.sqrt(np.pi) * frames))  # the filter's output std for unit input


def _random_rotation(rng: np.random.Generator, lo_deg: float, hi_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(lo_deg, hi_deg))).as_matrix()


def corrupt_rotations(rotations: np.ndarray, visibility: np.ndarray, rng: np.random.Generator,
                      scale: float = 1.0, wrong: bool = True) -> np.ndarray:
    """(T, 3, 3) true rotations and (T,) visibility → (T, 3, 3) predictor-like rotations.

    ``scale`` multiplies jitter and bias; ``wrong`` enables the gross errors of hidden frames.
    """
    rotations = np.asarray(rotations, float)
    vis = np.asarray(visibility, float)
    t = len(rotations)
    jitter, bias = (np.radians(s * scale) / np.sqrt(3.0) for s in noise_deg(vis))  # per rotvec component
    rotvec = rng.normal(size=(t, 3)) * jitter[:, None] + _correlated(rng, t, BIAS_FRAMES) * bias[:, None]
    out = rotations @ Rotation.from_rotvec(rotvec).as_matrix()
    if not wrong:
        return out
    p_enter = WRONG_ENTER_PROB * np.clip(1.0 - vis / WRONG_BELOW, 0.0, 1.0)
    draws = rng.random((t, 2))
    current = None
    for i in range(t):
        if vis[i] >= WRONG_BELOW or (current is not None and draws[i, 0] < WRONG_LEAVE_PROB):
            current = None
        elif current is None and draws[i, 0] < p_enter[i]:
            current = _random_rotation(rng, 40.0, 180.0)
        elif current is not None and draws[i, 1] < WRONG_SWITCH_PROB:
            current = _random_rotation(rng, 40.0, 180.0)
        if current is not None:
            out[i] = rotations[i] @ current
    return out
