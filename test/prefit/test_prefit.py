"""SMPL-T prefit building blocks on a short generated sequence."""
from __future__ import annotations

import numpy as np
import torch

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


def test_initialisation_fits_the_keypoints(generated, anny_fitting):
    folder, _ = generated
    seq = BehaveSequence(folder)
    kp = seq.keypoints()[:8]
    gt = seq.ground_truth().stacked_body()
    prior = PosePrior.load()
    orient, transl = _initial_placement(anny_fitting, kp, seq.intrinsics, "body25")
    # PnP on the rigid keypoints of a ~60-pixel person gets the depth to within a third.
    ratio = np.abs(transl[:, 2].numpy() / gt["transl"][:8, 2] - 1)
    assert np.median(ratio) < 0.25 and ratio.max() < 0.4
    fitted = initialise(anny_fitting, kp, seq.intrinsics, prior, PrefitConfig(init_iterations=30))
    start = anny_fitting.rest_params(8)
    start.global_orient, start.transl = orient, transl
    after = _reprojection_px(anny_fitting, fitted, kp, seq.intrinsics)
    # Down to the detector's noise (a few pixels at this size) from the rest pose's error.
    assert after < 0.6 * _reprojection_px(anny_fitting, start, kp, seq.intrinsics) and after < 6.0


def test_prefit_command_writes_results_eval_reads(generated, tmp_path):
    from vistracker_ros.cli.main import main
    from vistracker_ros.results import load_results

    folder, _ = generated
    assert main(["prefit", "--seq", str(folder), "--out", str(tmp_path / "smplt.json"), "--frames", "6"]) == 0
    results = load_results(tmp_path / "smplt.json")
    assert len(results.frames) == 6 and results.frames[0].body["body_pose"].shape == (19, 3)
    shapes = np.stack([f.body["shape"] for f in results.frames])
    assert np.ptp(shapes, axis=0).max() == 0.0   # one shape for the sequence
    assert main(["eval", "--pred", str(tmp_path / "smplt.json"), "--gt", str(folder)]) == 0
