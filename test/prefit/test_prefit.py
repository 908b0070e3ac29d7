"""SMPL-T prefit building blocks on a short generated sequence."""
from __future__ import annotations

import numpy as np
import pytest
import roma
import torch

from vistracker_ros.body import BodyParams
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.geometry import project
from vistracker_ros.prefit import PosePrior, PrefitConfig, initialise, learn_prior
from vistracker_ros.prefit.fit import _initial_placement


def _reprojection_px(model, params, keypoints, k):
    with torch.no_grad():
        uv = project(model.keypoints(model(params), "body25"), k).numpy()
    seen = keypoints[..., 2] > 0.3
    return np.linalg.norm(uv - keypoints[..., :2], axis=-1)[seen].mean()


def test_prior_learns_the_training_poses(tmp_path):
    rng = np.random.default_rng(0)
    poses = rng.normal(0.1, 0.2, (500, 19, 3))
    prior = learn_prior(poses)
    prior.save(tmp_path / "p.npz")
    again = PosePrior.load(tmp_path / "p.npz")
    typical = again(torch.as_tensor(poses[:10], dtype=torch.float32))
    odd = again(torch.as_tensor(poses[:10] + 2.0, dtype=torch.float32))
    assert typical.mean() < 2.0 < odd.min()
    np.testing.assert_allclose(again.mean, poses.reshape(500, -1).mean(0), atol=1e-5)


@pytest.mark.slow
def test_initialisation_fits_the_keypoints(generated, anny_prefit):
    folder, _ = generated
    seq = BehaveSequence(folder)
    kp = seq.keypoints()[:8]
    gt = seq.ground_truth().stacked_body()
    prior = PosePrior.load()
    orient, transl = _initial_placement(anny_prefit, kp, seq.intrinsics, "body25")
    # PnP on the rigid keypoints of a ~60-pixel person gets the depth to within a quarter,
    # within a half where the held box hides the torso's.
    ratio = np.abs(transl[:, 2].numpy() / gt["transl"][:8, 2] - 1)
    assert np.median(ratio) < 0.25 and ratio.max() < 0.5
    fitted = initialise(anny_prefit, kp, seq.intrinsics, prior, PrefitConfig(init_iterations=30))
    start = anny_prefit.rest_params(8)
    start.global_orient, start.transl = orient, transl
    after = _reprojection_px(anny_prefit, fitted, kp, seq.intrinsics)
    # Down to the detector's noise (a few pixels at this size) from the rest pose's error.
    assert after < 0.6 * _reprojection_px(anny_prefit, start, kp, seq.intrinsics) and after < 6.0


@pytest.mark.slow
def test_prefit_command_writes_results_eval_reads(generated, tmp_path, capsys):
    from vistracker_ros.cli.main import main
    from vistracker_ros.results import load_results

    folder, _ = generated
    assert main(["prefit", "--seq", str(folder), "--out", str(tmp_path / "smplt.json"), "--frames", "6"]) == 0
    assert "floor: no plane found" in capsys.readouterr().out  # 6 frames are too few to place one
    results = load_results(tmp_path / "smplt.json")
    assert len(results.frames) == 6 and results.frames[0].body["body_pose"].shape == (19, 3)
    shapes = np.stack([f.body["shape"] for f in results.frames])
    assert np.ptp(shapes, axis=0).max() == 0.0   # one shape for the sequence
    assert main(["eval", "--pred", str(tmp_path / "smplt.json"), "--gt", str(folder)]) == 0


def test_prefit_command_refuses_a_time_bound_it_cannot_use(generated, tmp_path, capsys):
    from vistracker_ros.cli.main import main

    folder, _ = generated
    args = ["prefit", "--seq", str(folder), "--out", str(tmp_path / "r.json")]
    with pytest.raises(SystemExit):
        main(args + ["--windowed", "--max-update-seconds", "0"])
    assert "--max-update-seconds: 0: must be positive" in capsys.readouterr().err
    assert main(args + ["--max-update-seconds", "0.45"]) == 2  # the batch fit has no updates
    assert "needs --windowed" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def _root_drift_cm(pred, gt) -> float:
    """RMS root error after one similarity alignment over all frames (the w=10 idea, roots only)."""
    from vistracker_ros.geometry import umeyama

    sim = umeyama(np.asarray(pred, float), np.asarray(gt, float))
    return float(100 * np.sqrt(((sim.apply(np.asarray(pred, float)) - gt) ** 2).sum(1).mean()))


@pytest.fixture(scope="module")
def walking(engine):
    """(sequence, ground-truth bodies) of a 40-frame walk towards the camera with a box."""
    import tempfile
    from pathlib import Path

    from vistracker_ros.data.scene import sample_scene, split_pool

    spec = sample_scene(11, "test", "carry_long", "boxlong", split_pool("test", 0))
    out = Path(tempfile.mkdtemp()) / "walk"
    engine.generate(spec, out, frames=40)
    seq = BehaveSequence(out)
    return seq, seq.ground_truth().stacked_body()


def test_lifter_initialisation_beats_the_mean_pose(walking, anny_prefit):
    from vistracker_ros.prefit.lifter import load_lifter

    seq, gt = walking
    kp = seq.keypoints()
    prior, cfg = PosePrior.load(), PrefitConfig(init_iterations=0)
    lifted = initialise(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=load_lifter())
    mean = torch.as_tensor(prior.mean).reshape(-1, 3).expand(len(kp), -1, -1)
    gt_pose = torch.as_tensor(gt["body_pose"], dtype=torch.float32)

    def joint_deg(pose):
        return torch.rad2deg(roma.rotmat_geodesic_distance(roma.rotvec_to_rotmat(pose),
                                                           roma.rotvec_to_rotmat(gt_pose))).mean().item()

    assert joint_deg(lifted.body_pose) < 0.8 * joint_deg(mean)
    # Placed by least squares, its depth is within a fifth of the truth.
    ratio = lifted.transl[:, 2].numpy() / gt["transl"][:, 2]
    assert np.median(np.abs(ratio - 1)) < 0.2


@pytest.mark.slow
def test_sequence_fit_keeps_translation_consistent(walking, anny_prefit):
    from vistracker_ros.body import BodyParams
    from vistracker_ros.prefit import fit_fixed_depth, fit_sequence
    from vistracker_ros.fitting import smooth_track
    from vistracker_ros.prefit.lifter import load_lifter

    seq, gt = walking
    kp = seq.keypoints()
    prior, lifter = PosePrior.load(), load_lifter()
    cfg = PrefitConfig(init_iterations=20, sequence_iterations=60)
    start = initialise(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=lifter)
    start = BodyParams(start.global_orient, start.body_pose, smooth_track(start.transl, cfg.smooth_init_frames),
                       start.shape)
    smplt, _ = fit_sequence(anny_prefit, kp, seq.intrinsics, prior, cfg, init=start)
    fixed = fit_fixed_depth(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=lifter)
    drift_smplt = _root_drift_cm(smplt.transl.numpy(), gt["transl"])
    drift_fixed = _root_drift_cm(fixed.transl.numpy(), gt["transl"])
    assert drift_smplt < 0.5 * drift_fixed, (drift_smplt, drift_fixed)
    # Eq. 1 lowers the keypoint error from where it starts.
    assert _reprojection_px(anny_prefit, smplt, kp, seq.intrinsics) < _reprojection_px(anny_prefit, start, kp,
                                                                                          seq.intrinsics)


@pytest.mark.slow
def test_windowed_fit_matches_the_batch_fit(walking, anny_prefit):
    from vistracker_ros.prefit import fit_sequence, fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq, _ = walking
    kp = seq.keypoints()
    prior, lifter = PosePrior.load(), load_lifter()
    cfg = PrefitConfig(init_iterations=20, sequence_iterations=60)
    batch, _ = fit_sequence(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=lifter)
    online, info = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter, window=32, stride=8,
                                iterations=20)
    assert info["updates"] == 5
    with torch.no_grad():
        vb, vo = anny_prefit(batch).vertices, anny_prefit(online).vertices
    # Depth is the weakly observed direction for a person of ~60 px: the two fits agree to
    # about a tenth of a metre, and they are equally far from the truth.
    assert (vb - vo).norm(dim=-1).mean() < 0.12  # metres, before any alignment
    gt_transl = walking[1]["transl"]
    # The root's drift from the truth (one similarity over all frames) over this 1.75 m walk: a
    # few centimetres (4.3 windowed, 1.9 batch).
    drift = _root_drift_cm(online.transl.numpy(), gt_transl)
    assert drift < 6.0 and _root_drift_cm(batch.transl.numpy(), gt_transl) < 3.0
    steps = online.transl.diff(dim=0).norm(dim=1).numpy()
    seams = np.arange(8 - 1, len(kp) - 1, 8)  # between the last frame of one publication and the next
    assert steps[seams].max() <= 2 * np.median(steps)


@pytest.mark.slow
def test_the_windowed_fit_smooths_each_frame_as_it_leaves_the_window(walking, anny_prefit):
    """SmoothNet online: the same frames out, each smoothed from the frames fitted by then,
    close to SmoothNet over the finished track and with less acceleration than the raw fit."""
    from vistracker_ros.prefit import fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter
    from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, load_smoothnet, smooth_body

    seq, gt = walking
    kp = seq.keypoints()
    prior, lifter, net = PosePrior.load(), load_lifter(), load_smoothnet(SMOOTHNET_BODY_PATH)
    cfg = PrefitConfig(init_iterations=20)
    args = (anny_prefit, kp, seq.intrinsics, prior, cfg, lifter)
    raw, _ = fit_windowed(*args, window=24, stride=8, iterations=15)
    online, _ = fit_windowed(*args, window=24, stride=8, iterations=15, smoother=net)
    offline = smooth_body(net, raw)
    assert online.transl.shape == raw.transl.shape
    torch.testing.assert_close(online.shape, raw.shape)  # SmoothNet leaves the shape alone
    with torch.no_grad():
        v_raw, v_online, v_offline = (anny_prefit(p).vertices for p in (raw, online, offline))

    def accel(v):
        return (v[2:] - 2 * v[1:-1] + v[:-2]).norm(dim=-1).mean().item()

    assert accel(v_online) < 0.7 * accel(v_raw), (accel(v_online), accel(v_raw))
    # 16 frames of lookahead (window − stride) against all of them: a few millimetres apart.
    assert (v_online - v_offline).norm(dim=-1).mean() < 0.01  # metres
    # The smoothed track is no farther from the truth than the raw one.
    gt_transl = gt["transl"]
    assert _root_drift_cm(online.transl.numpy(), gt_transl) < 1.1 * _root_drift_cm(raw.transl.numpy(), gt_transl)


@pytest.mark.slow
def test_mediapipe_landmarks_are_fitted_in_their_own_layout(walking, anny_prefit):
    """The 33 landmarks of the true bodies (2 px noise) fitted as they are, the lifter starting
    from their BODY_25 mapping: the track as close as the BODY_25 fit's above."""
    from vistracker_ros.prefit import fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq, gt = walking
    with torch.no_grad():
        truth = anny_prefit(BodyParams.from_numpy(gt))
        uv = project(anny_prefit.keypoints(truth, "mediapipe33"), seq.intrinsics).numpy()
    rng = np.random.default_rng(0)
    kp = np.concatenate([uv + rng.normal(0, 2.0, uv.shape), np.full(uv.shape[:2] + (1,), 0.9)], -1)
    cfg = PrefitConfig(layout="mediapipe33", init_iterations=20)
    online, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, PosePrior.load(), cfg, load_lifter(), window=32,
                             stride=8, iterations=20)
    assert _root_drift_cm(online.transl.numpy(), gt["transl"]) < 6.0
    with torch.no_grad():
        fitted = project(anny_prefit.keypoints(anny_prefit(online), "mediapipe33"), seq.intrinsics).numpy()
    assert np.median(np.linalg.norm(fitted - uv, axis=-1)) < 4.0  # px at 640 × 480
    with pytest.raises(ValueError, match="mediapipe33 keypoints have shape"):
        fit_windowed(anny_prefit, kp[:, :25], seq.intrinsics, PosePrior.load(), cfg, load_lifter(), window=32,
                     stride=8, iterations=1)


def test_multiscale_offsets_reach_a_lower_loss_in_the_same_evaluations(walking, anny_prefit):
    from vistracker_ros.prefit import fit_sequence
    from vistracker_ros.fitting import hat_basis
    from vistracker_ros.prefit.lifter import load_lifter

    basis = hat_basis(40)
    assert torch.equal(basis[:, :40], torch.eye(40))  # every frame still moves on its own
    assert torch.allclose(basis.sum(1), torch.full((40,), 7.0))  # spacings 1 … 64: each a partition of unity
    assert torch.equal(basis[:, -2:].sum(1), torch.ones(40)) and basis[0, -2] == 1  # the widest pair spans all
    seq, _ = walking
    kp = seq.keypoints()[:40]
    prior = PosePrior.load()
    start = initialise(anny_prefit, kp, seq.intrinsics, prior, PrefitConfig(init_iterations=20), lifter=load_lifter())
    losses = [fit_sequence(anny_prefit, kp, seq.intrinsics, prior, PrefitConfig(multiscale=m, w_ground=0), init=start,
                           iterations=20)[1]["final_loss"] for m in (False, True)]
    assert losses[1] < losses[0], losses


@pytest.mark.slow
def test_a_spent_time_bound_stops_each_update_after_one_evaluation(walking, anny_prefit):
    from vistracker_ros.prefit import fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq, _ = walking
    kp = seq.keypoints()[:32]
    prior, lifter, cfg = PosePrior.load(), load_lifter(), PrefitConfig(init_iterations=20)
    bounded, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter, window=16, stride=8,
                              iterations=30, max_update_seconds=1e-9)
    one, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter, window=16, stride=8, iterations=1)
    free, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter, window=16, stride=8, iterations=30)
    assert torch.equal(bounded.transl, one.transl) and torch.equal(bounded.body_pose, one.body_pose)
    assert (free.transl - one.transl).abs().max() > 1e-3  # the bound is what stopped them
    with pytest.raises(ValueError, match="max_update_seconds"):
        fit_windowed(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter, max_update_seconds=0.0)


def test_ground_plane_is_found_among_feet_with_wrong_depths():
    from vistracker_ros.prefit.ground import fit_ground_plane

    rng = np.random.default_rng(0)
    normal = np.array([0.0, -np.cos(0.4), -np.sin(0.4)])  # a camera pitched down by 23 degrees
    offset = -1.2
    t = 200
    on_floor = rng.uniform([-1.5, 0, 2.0], [1.5, 0, 6.0], (t, 3))
    on_floor -= (on_floor @ normal - offset)[:, None] * normal  # project onto the plane
    feet = np.repeat(on_floor[:, None], 6, axis=1) + normal * rng.uniform(0.0, 0.25, (t, 6, 1))
    feet[:, 0] = on_floor  # one foot point per frame on the floor, the others above it
    wrong = rng.random(t) < 0.3  # these frames' depths are off by 10-20 %: along their rays
    feet[wrong] *= rng.uniform(1.1, 1.2, (wrong.sum(), 1, 1))
    n, c, inliers = fit_ground_plane(feet)
    assert np.degrees(np.arccos(n @ normal)) < 1.0 and abs(c - offset) < 0.01
    assert inliers[~wrong].mean() > 0.95 and inliers[wrong].mean() < 0.2


def test_feet_along_one_line_place_a_level_floor_only():
    from vistracker_ros.prefit.ground import fit_ground_plane

    # A walk straight towards the camera: the feet span 4 m in depth but 2 cm across, which
    # leaves a free plane's roll about the walking line to the noise; a level camera's plane
    # has no roll to find.
    rng = np.random.default_rng(1)
    t = 64
    floor = np.stack([rng.normal(0.3, 0.02, t), 1.0 + rng.normal(0, 0.02, t), rng.uniform(2.0, 6.0, t)], 1)
    # One foot point per frame on the floor (1 m below the camera; y points down), the others above it.
    feet = np.repeat(floor[:, None], 6, axis=1) - np.array([0, 1, 0]) * rng.uniform(0.01, 0.2, (t, 6, 1))
    feet[:, 0] = floor
    with pytest.raises(ValueError, match="spread 0.0"):
        fit_ground_plane(feet, level=False)
    n, c, _ = fit_ground_plane(feet)
    assert n[0] == 0.0 and np.degrees(np.arccos(-n[1])) < 1.0 and abs(c + 1.0) < 0.02
    wandering = feet.copy()
    wandering[:, :, 0] += rng.uniform(-1.0, 1.0, (t, 1))  # the same walk, wandering 2 m across
    n, c, _ = fit_ground_plane(wandering, level=False)
    assert np.degrees(np.arccos(-n[1])) < 2.0 and abs(c + 1.0) < 0.03
    # Across the image at one depth, the level plane's pitch is not determined.
    across = feet[:, :, [2, 1, 0]] + np.array([-4.0, 0.0, 3.7])
    with pytest.raises(ValueError, match="spread 0.0"):
        fit_ground_plane(across)


def test_a_crouch_placed_too_far_does_not_tilt_the_floor():
    from vistracker_ros.prefit.ground import fit_ground_plane

    # test001's case: 100 upright walking frames on the floor (a camera pitched down 10°), then
    # 150 frames of a crouching push placed 12–23 % too far along their rays, whose torsos
    # lean 30° forwards. By inliers alone the crouch wins and tilts the plane.
    rng = np.random.default_rng(2)
    normal = np.array([0.0, -np.cos(np.radians(10)), -np.sin(np.radians(10))])
    offset = -1.5
    walk = np.linspace([-1.1, 0, 2.0], [0.2, 0, 3.7], 100)
    push = np.linspace([0.2, 0, 3.7], [0.4, 0, 4.6], 150) + rng.normal(0, 0.05, (150, 3)) * [1, 0, 1]
    on_floor = np.concatenate([walk, push])
    on_floor -= (on_floor @ normal - offset)[:, None] * normal
    feet = np.repeat(on_floor[:, None], 6, axis=1) + normal * rng.uniform(0.0, 0.25, (250, 6, 1))
    feet[:, 0] = on_floor
    feet[100:] *= rng.uniform(1.12, 1.23, (150, 1, 1))
    lean = np.array([0.0, -np.cos(np.radians(30)), np.sin(np.radians(30))]) @ np.array(
        [[1, 0, 0], [0, np.cos(np.radians(10)), -np.sin(np.radians(10))], [0, np.sin(np.radians(10)), np.cos(np.radians(10))]])
    torso = np.concatenate([np.repeat(normal[None], 100, 0), np.repeat(lean[None], 150, 0)])
    torso += rng.normal(0, 0.03, torso.shape)
    torso /= np.linalg.norm(torso, axis=1, keepdims=True)
    n, c, inliers = fit_ground_plane(feet)
    assert inliers[100:].mean() > 0.5 and np.degrees(np.arccos(n @ normal)) > 3.0
    n, c, inliers = fit_ground_plane(feet, torso=torso)
    assert np.degrees(np.arccos(n @ normal)) < 1.0 and abs(c - offset) < 0.02
    assert inliers[:100].mean() > 0.95 and inliers[100:].mean() < 0.05


@pytest.mark.slow
def test_the_floor_term_puts_the_feet_on_the_floor_the_true_feet_stand_on(walking, anny_prefit):
    from vistracker_ros.prefit import fit_sequence
    from vistracker_ros.prefit.ground import fit_ground_plane, foot_indices
    from vistracker_ros.prefit.lifter import load_lifter

    seq, gt = walking
    kp = seq.keypoints()
    prior, lifter = PosePrior.load(), load_lifter()
    fits = [fit_sequence(anny_prefit, kp, seq.intrinsics, prior,
                         PrefitConfig(init_iterations=20, sequence_iterations=60, w_ground=w), lifter=lifter)
            for w in (0.0, PrefitConfig.w_ground)]
    assert "ground_plane" not in fits[0][1]
    plane = fits[1][1]["ground_plane"]
    # The lowest foot of each frame moves onto the plane, and the depths come closer to the truth.
    height = [np.sqrt(np.mean(((info["feet"] @ plane["normal"]).min(1) - plane["offset"]) ** 2)) for _, info in fits]
    # About half (12.7 → 6.5 mm here; the ratio varies by a few percent between CPUs' float sums).
    assert height[1] < 0.6 * height[0], height
    error = [np.median(np.abs(p.transl[:, 2].numpy() / gt["transl"][:, 2] - 1)) for p, _ in fits]
    assert error[1] < error[0], error
    # The plane it fitted to the first fit's feet is the floor the true feet stand on.
    true_body = BodyParams(*(torch.as_tensor(gt[k], dtype=torch.float32)
                             for k in ("global_orient", "body_pose", "transl", "shape")))
    with torch.no_grad():
        true_feet = anny_prefit.keypoints(anny_prefit(true_body), "body25")[:, foot_indices("body25")]
    normal, level, _ = fit_ground_plane(true_feet.numpy().astype(np.float64))
    assert np.degrees(np.arccos(np.dot(plane["normal"], normal))) < 3.0 and abs(plane["offset"] - level) < 0.06


def test_floor_scale_is_the_true_height_over_the_fitted_one():
    from vistracker_ros.prefit.ground import floor_scale

    # A body fitted 30 % too far and too large has its floor 30 % lower: 1.3 m under a 1 m camera.
    assert floor_scale(-1.3, 1.0) == pytest.approx(1 / 1.3)
    assert floor_scale(0.8, 1.2) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="through the camera"):
        floor_scale(0.0, 1.0)


def test_a_known_pitch_places_the_floor_under_feet_that_stay_in_one_spot():
    from vistracker_ros.prefit.ground import find_floor, fit_ground_plane, floor_normal

    # A person turning on the spot 3 m ahead of a camera 1.2 m up, pitched 15° down: their feet
    # hardly move, so the plane's tilt cannot be fitted, but with the pitch known the floor is
    # found, and a frame whose depth is 20 % off is left out of it.
    rng = np.random.default_rng(0)
    n = floor_normal(15.0)
    assert np.allclose(n, [0.0, -np.cos(np.radians(15)), -np.sin(np.radians(15))])
    forward = np.cross([1.0, 0.0, 0.0], n)                       # along the floor, away from the camera
    spots = (np.array([1.0, 0.0, 0.0]) * rng.normal(0, 0.03, (60, 1)) + forward * (3.0 + rng.normal(0, 0.03, (60, 1)))
             - 1.2 * n)
    feet = np.stack([spots, spots + [0.1, 0.0, 0.0] + 0.08 * n], 1)    # 2 keypoints, the toe 8 cm higher
    feet[7] *= 1.2
    with pytest.raises(ValueError):
        fit_ground_plane(feet)
    normal, offset, inliers = find_floor(feet, pitch_deg=15.0)
    assert np.allclose(normal, n) and offset == pytest.approx(-1.2, abs=0.01)
    assert not inliers[7] and inliers.sum() >= 55


def test_a_known_camera_height_fixes_the_monocular_scale(walking, anny_prefit):
    """The keypoints place a body only up to one scale about the camera; with the camera's height
    above the floor the batch and the windowed fits put it at its true distance and size."""
    from dataclasses import replace

    from vistracker_ros.geometry.camera import project
    from vistracker_ros.prefit import fit_sequence, fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq, gt = walking
    assert seq.camera_height is not None and 0.5 < seq.camera_height < 2.0
    kp = seq.keypoints()
    prior, lifter = PosePrior.load(), load_lifter()
    cfg = PrefitConfig(init_iterations=20, sequence_iterations=60)
    true_depth = np.linalg.norm(gt["transl"], axis=1)

    def depth_error(params):
        return float(np.median(np.abs(np.linalg.norm(params.transl.numpy(), axis=1) / true_depth - 1)))

    plain, _ = fit_sequence(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=lifter)
    camera = replace(cfg, camera_height=seq.camera_height, camera_pitch=seq.camera_pitch)
    known, info = fit_sequence(anny_prefit, kp, seq.intrinsics, prior, camera, lifter=lifter)
    windowed, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, camera, lifter, window=16, stride=8, iterations=20)
    errors = [depth_error(p) for p in (plain, known, windowed)]
    k = info["camera_height_scale"]
    # The scale moved the depth by k; the floor now lies at the camera's height.
    assert abs(k - 1) > 0.02 and abs(info["ground_plane"]["offset"]) == pytest.approx(seq.camera_height, abs=0.03)
    # About 7 % without (the lifter's size), under 1 % with, batch and windowed.
    assert errors[1] < 0.02 and errors[1] < errors[0] - 0.03, errors
    assert errors[2] < 0.025, errors
    # The same image: the scaled body's keypoints project where the unscaled one's did.
    with torch.no_grad():
        uv = [project(anny_prefit.keypoints(anny_prefit(p), "body25").numpy(), seq.intrinsics) for p in (plain, known)]
    assert np.median(np.linalg.norm(uv[0] - uv[1], axis=-1)) < 2.0


def test_a_seated_body_may_have_its_feet_above_the_floor(anny_prefit):
    from vistracker_ros.body import MAIN_JOINTS
    from vistracker_ros.prefit.fit import _floor_term
    from vistracker_ros.prefit.ground import foot_indices, seated

    # Standing, the data engine's full crouch (thighs forward 1.3 rad, pelvis pitched forward
    # 0.6) and its seated pose (thighs level): (hip, knee, pelvis pitch) in radians.
    params = anny_prefit.rest_params(3)
    for i, (hip, knee, pitch) in enumerate(((0.0, 0.0, 0.0), (-1.3, 1.3, 0.6), (-1.55, 1.6, 0.0))):
        for side in ("left", "right"):
            params.body_pose[i, MAIN_JOINTS.index(f"{side}_hip"), 0] = hip
            params.body_pose[i, MAIN_JOINTS.index(f"{side}_knee"), 0] = knee
        params.global_orient[i, 0] = pitch
    with torch.no_grad():
        kp = anny_prefit.keypoints(anny_prefit(params), "body25")
    up = np.array([0.0, 1.0, 0.0])  # the canonical frame is y up
    assert seated(kp.numpy(), up, "body25").tolist() == [False, False, True]
    lowest = (kp[:, foot_indices("body25")] @ torch.as_tensor(up, dtype=kp.dtype)).min(1).values.numpy()

    def cost(i: int, above: float) -> float:  # the lowest foot this far above the floor (m)
        return float(_floor_term(kp[i:i + 1], (up, float(lowest[i]) - above), 0.3, "body25"))

    # 10 cm off the floor costs Geman–McClure's σ²r²/(σ² + r²) = 0.009 m²: above it a standing
    # or crouching body, not a seated one; below it all three.
    geman_mcclure = 0.3 ** 2 * 0.1 ** 2 / (0.3 ** 2 + 0.1 ** 2)
    assert np.allclose([cost(0, 0.1), cost(1, 0.1), cost(2, 0.1)], [geman_mcclure, geman_mcclure, 0.0], rtol=1e-4)
    assert np.allclose([cost(i, -0.1) for i in range(3)], geman_mcclure, rtol=1e-4)


def test_warm_frames_move_in_smaller_steps(walking, anny_prefit):
    from vistracker_ros.prefit import fit_sequence
    from vistracker_ros.prefit.lifter import load_lifter

    seq, _ = walking
    kp = seq.keypoints()[:12]
    prior, cfg = PosePrior.load(), PrefitConfig(warm_step=0.3, sequence_optimiser="adam")
    start = initialise(anny_prefit, kp, seq.intrinsics, prior, cfg, lifter=load_lifter())
    fitted, _ = fit_sequence(anny_prefit, kp, seq.intrinsics, prior, cfg, init=start, iterations=1, warm=8)
    # Adam's first step is lr along the sign of each gradient: warm_step × lr for the 8 warm frames.
    step = (fitted.transl - start.transl).abs().numpy()
    assert np.allclose(step[:8], cfg.warm_step * cfg.lr, rtol=1e-3)
    assert np.allclose(step[8:], cfg.lr, rtol=1e-3)


@pytest.mark.slow
def test_frames_without_a_person_in_view_are_not_tracked(walking, tmp_path, with_keypoint_confidence):
    from vistracker_ros.evaluation import evaluate
    from vistracker_ros.prefit.run import run_prefit, smooth_results

    seq, _ = walking
    # The same sequence with the detector finding nobody in its first 5 frames.
    copy = with_keypoint_confidence(seq.root, tmp_path / "walk", 5, 0.0)
    results, _ = run_prefit(BehaveSequence(copy), "smplt", frames=20)
    assert [f.valid for f in results.frames] == [False] * 5 + [True] * 15
    assert all(f.body is not None for f in results.frames)  # the fit's guess stays in the file
    assert [f.valid for f in smooth_results(results).frames] == [f.valid for f in results.frames]
    report = evaluate(results, BehaveSequence(copy).ground_truth(), samples=500)
    assert len(report.missing_frames) == 5 + 20  # the 5 not tracked and the 20 not fitted


def test_turned_views_are_detections_of_the_bodies_they_return(walking, anny_prefit):
    from vistracker_ros.prefit.lifter import LifterData, TurnedViews, keypoint_features

    seq, gt = walking
    k = seq.intrinsics
    data = LifterData(keypoint_features(seq.keypoints(), k), gt,
                      np.tile([k.fx, k.fy, k.cx, k.cy, k.width, k.height], (len(gt["transl"]), 1)))
    idx = np.arange(0, 40, 2)
    for mirrored in (0.0, 1.0):
        views = TurnedViews(data, anny_prefit, mirrored=mirrored)
        det, bodies, cams = views.sample(np.random.default_rng(3), idx)
        again, _, _ = views.sample(np.random.default_rng(3), idx)
        np.testing.assert_array_equal(det, again)   # deterministic for a seed
        assert det.shape == (20, 25, 3) and cams.shape == (20, 4)
        # Only the view changed: the same joint rotations (or their mirror image) and shape,
        # the body turned about the camera's vertical axis, so every body axis keeps its height.
        source = BodyParams(*(torch.as_tensor(gt[n][idx], dtype=torch.float32)
                              for n in ("global_orient", "body_pose", "transl", "shape")))
        if mirrored:
            source = anny_prefit.mirror(source)
        np.testing.assert_allclose(bodies["body_pose"], source.body_pose.numpy(), atol=1e-6)
        before = roma.rotvec_to_rotmat(source.global_orient)
        after = roma.rotvec_to_rotmat(torch.as_tensor(bodies["global_orient"]))
        np.testing.assert_allclose(after[:, 1].numpy(), before[:, 1].numpy(), atol=1e-4)
        turned = torch.rad2deg(roma.rotmat_geodesic_distance(before, after))
        assert turned.max() > 60
        # The detections are those bodies' keypoints with the detector's pixel noise.
        params = BodyParams(*(torch.as_tensor(bodies[n], dtype=torch.float32)
                              for n in ("global_orient", "body_pose", "transl", "shape")))
        with torch.no_grad():
            uv = project(anny_prefit.keypoints(anny_prefit(params), "body25"), k).numpy()
        seen = det[..., 2] > 0.3
        err = np.linalg.norm(uv - det[..., :2], axis=-1)[seen]
        assert seen.mean() > 0.5 and np.median(err) < 8.0
    # Some keypoints are hidden behind the body or an occluder: low confidence or none.
    assert 0.02 < (det[..., 2] < 0.3).mean() < 0.6


def test_a_lifter_for_mediapipe_landmarks_learns_from_their_views_and_starts_the_fit(walking, anny_prefit, tmp_path):
    """TurnedViews in MediaPipe's layout, a few training steps lowering the loss, and the
    prefit's lift reading the 33 landmarks with it (no conversion)."""
    from vistracker_ros.prefit.fit import lift
    from vistracker_ros.prefit.lifter import (KeypointLifter, LifterData, LifterTrainConfig, TurnedViews, _loss,
                                              _targets, keypoint_features, train_lifter)

    seq, gt = walking
    k = seq.intrinsics
    cams = np.tile([k.fx, k.fy, k.cx, k.cy, k.width, k.height], (len(gt["transl"]), 1))
    with torch.no_grad():
        uv = project(anny_prefit.keypoints(anny_prefit(BodyParams.from_numpy(gt)), "mediapipe33"), k).numpy()
    kp = np.concatenate([uv, np.full(uv.shape[:2] + (1,), 0.9)], -1)
    data = LifterData(keypoint_features(kp, k), gt, cams)
    det, _, _ = TurnedViews(data, anny_prefit, layout="mediapipe33").sample(np.random.default_rng(0), np.arange(8))
    assert det.shape == (8, 33, 3)
    cfg = LifterTrainConfig(iterations=150, batch=32, validate_every=50, turned=0.0, layout="mediapipe33")
    net = train_lifter(data, data, tmp_path / "lifter.pt", cfg, model=anny_prefit)
    assert net.layout == "mediapipe33" and net.config["in_dim"] == 33 * 3 + 3
    rot, shape = _targets(gt)
    x = torch.as_tensor(data.features)
    untrained = KeypointLifter(**net.config).eval()
    with torch.no_grad():
        assert _loss(net, x, rot, shape, cfg)[0] < 0.8 * _loss(untrained, x, rot, shape, cfg)[0]
    orient, pose, shapes = lift(net, kp, k, "mediapipe33")
    assert orient.shape == (40, 3) and pose.shape[0] == 40 and shapes.shape[0] == 40


def test_the_cli_fit_takes_the_window_from_the_configuration(generated, anny_prefit, monkeypatch):
    import copy

    import vistracker_ros.config as config
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit.run import run_prefit

    folder, _ = generated
    seq = BehaveSequence(folder)
    doc = copy.deepcopy(config.load_config())
    doc["prefit"]["ros__parameters"].update(window=8, stride=4, iterations=5)
    monkeypatch.setattr(config, "load_config", lambda path=None: doc)
    _, info = run_prefit(seq, "windowed", model=anny_prefit)
    assert info["updates"] == 4  # 16 frames in updates of 4 new frames each
    doc["prefit"]["ros__parameters"].update(stride=8)
    assert run_prefit(seq, "windowed", model=anny_prefit)[1]["updates"] == 2
    # Arguments win over the configuration.
    assert run_prefit(seq, "windowed", model=anny_prefit, stride=4)[1]["updates"] == 4
