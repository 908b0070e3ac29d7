"""SmoothNet: windowing and overlap averaging, and the shipped object-rotation weights."""
from __future__ import annotations

import numpy as np
import pytest
import roma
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


@pytest.mark.slow
def test_shipped_body_smoothnet_lowers_the_acceleration_error(anny_fitting):
    """Ground-truth bodies with jitter in pose and depth: smoothed, their vertex acceleration
    error falls by more than half."""
    from vistracker_ros.body import BodyParams
    from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, smooth_body
    from vistracker_ros.geometry.rotations import second_difference

    from vistracker_ros.data.engine import Engine
    from vistracker_ros.data.scene import sample_scene, split_pool

    spec = sample_scene(4, "synth", "lift_and_carry", "boxmedium", split_pool("synth", 0))
    truth = BodyParams.from_numpy(Engine(render=False).ground_truth(spec, frames=96).stacked_body())
    rng = np.random.default_rng(0)
    noisy = BodyParams(truth.global_orient + torch.tensor(rng.normal(0, 0.02, (96, 3)), dtype=torch.float32),
                       truth.body_pose + torch.tensor(rng.normal(0, 0.03, truth.body_pose.shape), dtype=torch.float32),
                       truth.transl + torch.tensor(rng.normal(0, [0.005, 0.005, 0.03], (96, 3)), dtype=torch.float32),
                       truth.shape)
    smoothed = smooth_body(load_smoothnet(SMOOTHNET_BODY_PATH), noisy)
    with torch.no_grad():
        v_true, v_noisy, v_smooth = (anny_fitting(p).vertices for p in (truth, noisy, smoothed))

    def accel_error(v):
        return (second_difference(v, 0) - second_difference(v_true, 0)).norm(dim=-1).mean()

    assert accel_error(v_smooth) < 0.5 * accel_error(v_noisy)
    # Joints and translation stay near the truth (within 5° and a hand's width): the net learned the
    # prefit's own errors (biased poses, a depth scale it cannot see within one window), not white noise.
    joints = lambda p: roma.rotvec_to_rotmat(p.body_pose)  # noqa: E731
    assert roma.rotmat_geodesic_distance(joints(smoothed), joints(truth)).mean() < np.radians(5.0)
    assert (smoothed.transl - truth.transl).norm(dim=-1).max() < 0.15
