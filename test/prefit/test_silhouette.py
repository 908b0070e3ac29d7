"""The prefit's person-mask term: its distances, and bodies that fill a real photograph's silhouette."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vistracker_ros.errors import PrefitError
from vistracker_ros.prefit.silhouette import Silhouettes

REAL = Path(__file__).resolve().parents[3] / "shared" / "real_samples" / "coco_basketball"


def test_points_inside_the_mask_cost_nothing_outside_it_grows_and_frames_without_a_mask_none():
    person = np.zeros((120, 160), bool)
    person[40:80, 60:100] = True
    sil = Silhouettes([person, None], samples=64)
    grid = torch.stack(torch.meshgrid(torch.arange(60.0, 100.0, 2.0), torch.arange(40.0, 80.0, 2.0),
                                      indexing="xy"), -1).reshape(-1, 2)
    covering = grid[None].repeat(2, 1, 1)
    loss = sil.loss(covering, sigma_px=25.0)
    assert loss.shape == (2,) and loss[1] == 0          # no mask: no term
    assert loss[0] < 0.1 * 25.0 ** 2                     # covers the mask (to a pixel), stays inside it
    shifted = (covering + torch.tensor([30.0, 0.0])).requires_grad_(True)
    off = sil.loss(shifted, sigma_px=25.0)
    assert off[0] > 10 * loss[0]
    off.sum().backward()
    assert shifted.grad[0, :, 0].mean() > 0              # the gradient pushes the points back (to −x)


def test_frames_prepared_one_by_one_join_as_the_window_prepared_at_once():
    rng = np.random.default_rng(0)
    masks = [np.zeros((60, 80), bool) for _ in range(3)]
    for i, m in enumerate(masks):
        m[10 + i:40, 20:50 + 5 * i] = True
    whole = Silhouettes(masks, samples=16)
    joined = Silhouettes.cat([Silhouettes([m], samples=16) for m in masks[:2]] + [None])
    assert torch.equal(joined.dt[:2], whole.dt[:2]) and joined.weight.tolist() == [1.0, 1.0, 0.0]
    uv = torch.as_tensor(rng.uniform(0, 80, (3, 20, 2)), dtype=torch.float32)
    assert joined.loss(uv, 25.0)[2] == 0 and joined.loss(uv, 25.0)[0] > 0
    assert Silhouettes.cat([None, None]) is None
    with pytest.raises(ValueError, match="different sizes"):
        Silhouettes.cat([Silhouettes([masks[0]]), Silhouettes([np.ones((30, 40), bool)])])


def test_the_per_frame_baseline_does_not_take_the_mask_term(generated):
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit.run import run_prefit

    with pytest.raises(PrefitError, match="smplt and windowed fits, not fixed-depth"):
        run_prefit(BehaveSequence(generated[0]), "fixed-depth", frames=8, silhouette=1.0)


def test_the_windowed_fit_fills_the_masks_where_the_keypoints_mislead_it(generated, anny_prefit):
    """Keypoints spread 15 % wider than the person (a detector's on a small, occluded person)
    place a too-large or too-near body; the masks pull it back onto the person."""
    from dataclasses import replace

    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.evaluation import mask_iou
    from vistracker_ros.geometry import silhouette as mesh_silhouette
    from vistracker_ros.prefit import PosePrior, PrefitConfig, fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq = BehaveSequence(generated[0])
    kp = seq.keypoints().copy()
    centre = kp[:, 8:9, :2]                                 # BODY_25's mid-hip
    kp[..., :2] = centre + 1.15 * (kp[..., :2] - centre)
    frames = [seq.frame(i) for i in range(len(kp))]
    silhouettes = Silhouettes([f.person_mask for f in frames], [f.object_mask for f in frames], samples=64)
    prior, lifter, cfg = PosePrior.load(), load_lifter(), PrefitConfig(silhouette_points=200)
    ious = []
    for weight in (0.0, 1.0):
        params, _ = fit_windowed(anny_prefit, kp, seq.intrinsics, prior, replace(cfg, w_silhouette=weight), lifter,
                                 window=8, stride=4, iterations=20, silhouettes=silhouettes)
        vertices = anny_prefit(params).vertices.detach().numpy()
        ious.append(np.mean([mask_iou(mesh_silhouette(v, anny_prefit.faces.numpy(), seq.intrinsics), f.person_mask)
                             for v, f in zip(vertices, frames)]))
    assert ious[1] > ious[0] + 0.03, ious


@pytest.mark.slow
@pytest.mark.skipif(not REAL.exists(), reason="the shared real sample is not here")
def test_on_a_real_photograph_the_body_fills_its_silhouette_and_keeps_its_keypoints(tmp_path):
    from vistracker_ros.prefit.benchmark import real_photo_fit

    plain = real_photo_fit(REAL, tmp_path / "plain")
    filled = real_photo_fit(REAL, tmp_path / "filled", silhouette=1.0)
    assert plain["body_iou"] < 0.66 and filled["body_iou"] >= 0.7
    assert filled["keypoint_error_median"] <= plain["keypoint_error_median"] + 0.002


def _collapsed(kp: np.ndarray, factor: float = 0.35) -> np.ndarray:
    """BODY_25 keypoints squeezed towards the mid-hip in height: MediaPipe's head and shoulders
    at the hips of a far person seen from behind."""
    out = kp.copy()
    out[..., 1] = kp[..., 8:9, 1] + factor * (kp[..., 1] - kp[..., 8:9, 1])
    return out


def test_keypoints_that_do_not_span_their_mask_are_told_apart(generated):
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit.silhouette import keypoints_span_mask

    seq = BehaveSequence(generated[0])
    kp, frame = seq.keypoints()[0], seq.frame(0)
    assert keypoints_span_mask(kp, frame.person_mask)
    assert not keypoints_span_mask(_collapsed(kp), frame.person_mask)
    few = kp.copy()
    few[4:, 2] = 0.0                                         # 4 confident keypoints: too few to tell
    assert keypoints_span_mask(_collapsed(few), frame.person_mask)
    assert keypoints_span_mask(_collapsed(kp), np.zeros_like(frame.person_mask))  # no mask: nothing to tell
    both = Silhouettes([frame.person_mask] * 2, samples=16, keypoints=np.stack([kp, _collapsed(kp)]))
    assert both.keypoints_agree.tolist() == [True, False]
    assert Silhouettes([frame.person_mask], samples=16).keypoints_agree.tolist() == [True]


@pytest.mark.skipif(not REAL.exists(), reason="the shared real sample is not here")
def test_a_real_photographs_openpose_keypoints_span_its_mask(tmp_path):
    from vistracker_ros.data.behave import single_frame_sequence
    from vistracker_ros.prefit.silhouette import keypoints_span_mask

    seq = single_frame_sequence(REAL, tmp_path)
    assert keypoints_span_mask(seq.keypoints()[0], seq.frame(0).person_mask)


def test_frames_whose_keypoints_collapse_are_carried_by_the_mask_and_their_neighbours(generated, anny_prefit):
    """Keypoints squeezed into the lower body in the middle frames of each window: trusted, they
    pull those bodies small and away; not trusted (the check), the masks and the frames
    around carry them, and the bodies stay near the fit to the true keypoints."""
    from dataclasses import replace

    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit import PosePrior, PrefitConfig, fit_windowed
    from vistracker_ros.prefit.lifter import load_lifter

    seq = BehaveSequence(generated[0])
    clean = seq.keypoints()
    bad = np.arange(len(clean)) % 8 >= 4                    # frames 4–7, 12–15
    kp = clean.copy()
    kp[bad] = _collapsed(kp[bad])
    frames = [seq.frame(i) for i in range(len(kp))]
    prior, lifter = PosePrior.load(), load_lifter()
    cfg = PrefitConfig(silhouette_points=200, w_silhouette=1.0)

    def centres(keypoints, off_mask):
        silhouettes = Silhouettes([f.person_mask for f in frames], [f.object_mask for f in frames], samples=64,
                                  keypoints=keypoints)
        params, _ = fit_windowed(anny_prefit, keypoints, seq.intrinsics, prior,
                                 replace(cfg, w_keypoints_off_mask=off_mask), lifter, window=8, stride=4,
                                 iterations=20, silhouettes=silhouettes)
        with torch.no_grad():
            return silhouettes.keypoints_agree.numpy(), anny_prefit(params).vertices.mean(1).numpy()

    agree, reference = centres(clean, 1.0)
    assert agree.all()
    agree, trusted = centres(kp, 1.0)
    assert agree.tolist() == (~bad).tolist()
    _, carried = centres(kp, cfg.w_keypoints_off_mask)
    off_trusted = np.linalg.norm(trusted - reference, axis=1)[bad].mean()
    off_carried = np.linalg.norm(carried - reference, axis=1)[bad].mean()
    assert off_carried < 0.5 * off_trusted, (off_carried, off_trusted)
