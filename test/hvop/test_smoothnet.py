"""SmoothNet: windowing and overlap averaging, and the shipped object-rotation weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.objects import rotation_angle_deg
from vistracker_ros.smoothnet import SmoothNet, load_smoothnet, smooth_rotations, smooth_sequence


class _Shift(SmoothNet):
    """A SmoothNet whose output is its input plus one: overlap averaging must keep that exact."""

    def forward(self, x):
        return x + 1.0


@pytest.mark.parametrize("length", [5, 64, 100, 203])
def test_windows_cover_every_frame_once_averaged(length):
    x = np.random.default_rng(0).normal(size=(length, 4)).astype(np.float32)
    out = smooth_sequence(_Shift(), x, stride=7)
    assert out.shape == x.shape
    np.testing.assert_allclose(out, x + 1.0, atol=1e-5)


def test_relative_windows_do_not_depend_on_position():
    torch.manual_seed(0)
    net = SmoothNet().eval()
    x = np.cumsum(np.random.default_rng(1).normal(size=(90, 3)), axis=0).astype(np.float32)
    a = smooth_sequence(net, x, relative=True)
    b = smooth_sequence(net, x + np.float32(5.0), relative=True)
    np.testing.assert_allclose(b - 5.0, a, atol=1e-4)


def test_shipped_object_smoothnet_removes_jitter():
    """A steady turn with 5° of white jitter comes out closer to the truth than it went in."""
    t = np.arange(150)
    truth = Rotation.from_euler("yx", np.stack([np.radians(0.8 * t), np.radians(10 * np.sin(t / 20))], 1)).as_matrix()
    rng = np.random.default_rng(2)
    noisy = truth @ Rotation.from_rotvec(rng.normal(0, np.radians(5) / np.sqrt(3), (150, 3))).as_matrix()
    smoothed = smooth_rotations(load_smoothnet(), noisy)
    err_in = rotation_angle_deg(truth, noisy).mean()
    err_out = rotation_angle_deg(truth, smoothed).mean()
    assert err_out < 0.6 * err_in, (err_in, err_out)
    np.testing.assert_allclose(np.linalg.det(smoothed), 1.0, atol=1e-5)
