"""HVOP-Net: masking, infill of an occluded run from the body's motion, autoregressive joins,
the sliding window, and the benchmark's corruption."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.hvop import HVOPInfill, HVOPNet, ObjectTrack, SlerpInfill, load_hvop
from vistracker_ros.hvop.corruption import corrupt_rotations
from vistracker_ros.hvop.online import HvopInput, SlidingInfill
from vistracker_ros.hvop.sequences import PoseSequence, body_features
from vistracker_ros.objects import Symmetry, rotation_angle_deg
from vistracker_ros.smoothnet import load_smoothnet


def _yaw(deg: np.ndarray) -> np.ndarray:
    """Rotations about the camera's vertical (y) axis."""
    deg = np.asarray(deg, float)
    return Rotation.from_rotvec(np.stack([np.zeros_like(deg), np.radians(deg), np.zeros_like(deg)], -1)).as_matrix()


@pytest.fixture(scope="module")
def turning(short_sequence):
    """A person who turns 90° and back while holding an object, and the object turning with them."""
    seq = PoseSequence.from_results(short_sequence, "short")
    t = np.arange(160)
    yaw = np.where((t >= 50) & (t < 110), 90.0 * np.sin(np.pi * (t - 50) / 60.0) ** 2, 0.0)
    q = _yaw(yaw)
    body_rot = np.repeat(seq.body_rot[:1], len(t), axis=0)
    body_rot[:, 0] = q @ body_rot[:, 0]
    body_transl = np.repeat(seq.body_transl[:1], len(t), axis=0)
    obj = q @ Rotation.from_euler("xz", [20, 35], degrees=True).as_matrix()
    return body_rot, body_transl, obj


@pytest.fixture(scope="module")
def hvop():
    return load_hvop()


def test_fully_visible_sequence_passes_through(turning, hvop):
    body_rot, body_transl, obj = turning
    track = ObjectTrack(body_rot, body_transl, obj, np.ones(len(obj)))
    assert rotation_angle_deg(obj, HVOPInfill(hvop)(track)).max() < 1e-3
    # Through the SmoothNet in front of it, a clean input stays within a few degrees.
    assert rotation_angle_deg(obj, HVOPInfill(hvop, load_smoothnet())(track)).mean() < 3.0


def test_occluded_run_follows_the_body(turning, hvop):
    """The object is hidden while the person turns away and back: interpolating between the
    visible ends sees no turn at all, HVOP-Net follows the body's rotation."""
    body_rot, body_transl, obj = turning
    vis = np.ones(len(obj))
    vis[55:105] = 0.05
    track = ObjectTrack(body_rot, body_transl, obj, vis)
    hidden = vis < 0.5
    err_hvop = rotation_angle_deg(obj, HVOPInfill(hvop)(track))[hidden].mean()
    err_slerp = rotation_angle_deg(obj, SlerpInfill()(track))[hidden].mean()
    assert err_slerp > 40.0
    assert err_hvop < 0.5 * err_slerp, (err_hvop, err_slerp)


def test_the_heading_fill_turns_with_the_person_and_not_when_they_bend():
    """Hidden while the person turns 90° about the vertical: the fill follows the turn. Hidden
    while they bend 40° forward and back, holding an upright bin: it stays upright (in the
    root's own frame it would tilt by 40°)."""
    from vistracker_ros.hvop.infill import heading_fill

    t = np.arange(160)
    bump = lambda deg: np.where((t >= 50) & (t < 110), deg * np.sin(np.pi * (t - 50) / 60.0) ** 2, 0.0)  # noqa: E731
    standing = Rotation.from_euler("x", 180, degrees=True).as_matrix()   # body up = the camera's −y
    turned = _yaw(bump(90.0)) @ standing
    hidden = (t >= 55) & (t < 105)
    held = turned @ Rotation.from_euler("xz", [20, 35], degrees=True).as_matrix()
    assert rotation_angle_deg(held, heading_fill(held, turned, ~hidden)).max() < 1e-6
    bent = standing @ Rotation.from_rotvec(np.outer(np.radians(bump(40.0)), [1.0, 0, 0])).as_matrix()
    upright = np.repeat(held[:1], len(t), 0)
    assert rotation_angle_deg(upright, heading_fill(upright, bent, ~hidden)).max() < 1e-6
    root_frame = bent @ np.transpose(bent[:1], (0, 2, 1)) @ upright
    assert rotation_angle_deg(upright, root_frame)[80] > 39.0


class _Recording(HVOPInfill):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.calls = []

    def clip_rotations(self, body_rot, body_transl, six, visible):
        out = super().clip_rotations(body_rot, body_transl, six, visible)
        self.calls.append((six.copy(), visible.copy(), out.copy()))
        return out


def test_autoregressive_clips_condition_on_committed_frames():
    torch.manual_seed(0)
    net = HVOPNet(body_dim=20 * 6 + 3).eval()
    rng = np.random.default_rng(0)
    t = 400
    rot = Rotation.random(t, random_state=1).as_matrix()
    vis = rng.random(t)
    track = ObjectTrack(np.repeat(np.eye(3)[None, None], t, 0).repeat(20, 1).astype(np.float32),
                        np.zeros((t, 3), np.float32), rot, vis)
    infill = _Recording(net, clip=180, stride=30)
    out = infill(track)
    starts = [0, 30, 60, 90, 120, 150, 180, 210, 240]
    assert len(infill.calls) == len(starts)
    assert [len(c[0]) for c in infill.calls] == [min(180, t - s) for s in starts]
    six_out = out[:, :, :2].reshape(t, 6)
    for s, (six, visible, _) in zip(starts[1:], infill.calls[1:]):
        assert visible[:30].all()
        np.testing.assert_allclose(six[:30], six_out[s:s + 30], atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(out), 1.0, atol=1e-5)
    # Visible frames keep their input.
    assert rotation_angle_deg(rot[vis >= 0.5], out[vis >= 0.5]).max() < 1e-3


@pytest.mark.slow
def test_sliding_window_emits_every_frame_once_in_order(turning, hvop):
    body_rot, body_transl, obj = turning
    vis = np.ones(len(obj))
    vis[55:105] = 0.05
    window = SlidingInfill(HVOPInfill(hvop), lag=20, every=5)
    out = []
    for i in range(len(obj)):
        ready = window.push(1000 + i, HvopInput(body_rot[i], body_transl[i], obj[i], np.zeros(3), vis[i]))
        assert window.pending <= 20 + 5
        out += ready
    out += window.flush()
    assert [stamp for stamp, _ in out] == [f.stamp_ns for _, f in out] == [1000 + i for i in range(len(obj))]
    out = [f for _, f in out]
    rot = np.stack([f.rotation for f in out])
    hidden = vis < 0.5
    err_online = rotation_angle_deg(obj, rot)[hidden].mean()
    err_slerp = rotation_angle_deg(obj, SlerpInfill()(ObjectTrack(body_rot, body_transl, obj, vis)))[hidden].mean()
    assert err_online < 0.6 * err_slerp, (err_online, err_slerp)


def test_corruption_grows_as_visibility_falls():
    rot = Rotation.random(3000, random_state=0).as_matrix()
    rng = np.random.default_rng(0)
    err_vis = rotation_angle_deg(rot, corrupt_rotations(rot, np.ones(3000), rng))
    err_mid = rotation_angle_deg(rot, corrupt_rotations(rot, np.full(3000, 0.5), rng))
    err_hidden = rotation_angle_deg(rot, corrupt_rotations(rot, np.zeros(3000), rng))
    assert err_vis.mean() < 6.0 < err_mid.mean() < err_hidden.mean()
    assert (err_hidden > 40.0).mean() > 0.5  # mostly wrong, not just noisy
    assert (err_vis > 40.0).mean() == 0.0


def test_body_features_are_translation_invariant():
    rot = Rotation.random(40, random_state=0).as_matrix().reshape(2, 20, 3, 3).astype(np.float32)
    transl = np.random.default_rng(0).normal(size=(2, 3)).astype(np.float32)
    a = body_features(rot, transl)
    b = body_features(rot, transl + 3.0)
    assert a.shape == (2, 123)
    torch.testing.assert_close(a, b)


def test_sliding_infill_carries_the_last_pose_with_the_body_through_frames_without_one():
    from vistracker_ros.body import MAIN_JOINTS
    from vistracker_ros.runtime import Dropped

    torch.manual_seed(0)
    body_dim = (1 + len(MAIN_JOINTS)) * 6 + 3
    stage = SlidingInfill(HVOPInfill(HVOPNet(body_dim)), lag=2, every=1, window=8)
    rot = np.tile(np.eye(3), (len(MAIN_JOINTS) + 1, 1, 1))
    assert isinstance(stage.push(0, HvopInput(rot, np.zeros(3), None, None, 0.0))[0][1], Dropped)
    stage.push(1, HvopInput(rot, np.zeros(3), np.eye(3), np.array([0.0, 0.0, 2.0]), 0.9))
    stage.push(2, HvopInput(rot, np.array([0.5, 0.0, 0.0]), None, None, 0.7))
    out = dict(stage.push(3, HvopInput(rot, np.zeros(3), np.eye(3), np.array([0.0, 0.0, 2.0]), 0.9)) + stage.flush())
    assert out[2].occluded and out[2].visibility == 0.0
    assert np.allclose(out[2].translation, [0.5, 0.0, 2.0])   # moved with the body's root


@pytest.mark.parametrize("symmetry", [Symmetry.none(), Symmetry.box(), Symmetry.axial((0, 1, 0), flip=True),
                                      Symmetry.spherical()])
def test_the_training_loss_is_zero_on_an_equivalent_pose_and_not_on_another(symmetry):
    from vistracker_ros.geometry.rotations import rot6d
    from vistracker_ros.hvop.train import HvopTrainConfig, _loss

    gt = Rotation.from_rotvec(np.outer(np.linspace(0, 1, 40), [0.2, 0.5, -0.1])).as_matrix()
    equivalent = {"none": lambda: np.eye(3), "discrete": lambda: symmetry.rotations[1],
                  "axial": lambda: Rotation.from_rotvec([0, 2.0, 0]).as_matrix() @ symmetry.equivalents()[0][1],
                  "spherical": lambda: Rotation.from_rotvec([0.4, 1.0, 0]).as_matrix()}[symmetry.kind]()
    tilt = Rotation.from_rotvec([0.3, 0, 0.2]).as_matrix()
    g, m = (torch.tensor(a)[None] for a in symmetry.equivalents())
    target = torch.tensor(gt, dtype=torch.float32)[None]
    visible = torch.zeros(1, 40, dtype=torch.bool)
    loss = lambda r: float(_loss(torch.tensor(rot6d(r), dtype=torch.float32)[None], target, visible, g, m,  # noqa: E731
                                 HvopTrainConfig()))
    assert loss(gt @ equivalent) < 1e-5
    if symmetry.kind == "spherical":
        assert loss(gt @ tilt) < 1e-5
    else:
        assert loss(gt @ tilt) > 0.05


def test_the_sliding_window_keeps_a_symmetric_object_on_one_member(hvop):
    """A box turning 300° whose frames answer random members of its class: the windows' chains
    of members continue from what was sent out, so the output turns as smoothly as the box
    (a chain restarted at each window's first frame turned it by a half turn)."""
    rng = np.random.default_rng(0)
    t = 400
    motion = _yaw(np.linspace(0, 300, t))
    box = Symmetry.box()
    raw = motion @ box.rotations[rng.integers(0, 4, t)]
    body = np.repeat(Rotation.from_euler("x", 180, degrees=True).as_matrix()[None, None], t, 0).repeat(20, 1)
    window = SlidingInfill(HVOPInfill(hvop), lag=20, every=5, symmetry=box)
    out = []
    for i in range(t):
        out += window.push(i, HvopInput(body[i].astype(np.float32), np.zeros(3, np.float32), raw[i], np.zeros(3), 1.0))
    out += window.flush()
    rot = np.stack([f.rotation for _, f in out])
    assert box.error_deg(motion, rot).max() < 1e-3
    assert rotation_angle_deg(rot[:-1], rot[1:]).max() < 1.0
