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


def test_only_the_batch_fit_takes_the_mask_term(generated):
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit.run import run_prefit

    with pytest.raises(PrefitError, match="batch fit"):
        run_prefit(BehaveSequence(generated[0]), "windowed", frames=8, silhouette=1.0)


@pytest.mark.slow
@pytest.mark.skipif(not REAL.exists(), reason="the shared real sample is not here")
def test_on_a_real_photograph_the_body_fills_its_silhouette_and_keeps_its_keypoints(tmp_path):
    from vistracker_ros.prefit.benchmark import real_photo_fit

    plain = real_photo_fit(REAL, tmp_path / "plain")
    filled = real_photo_fit(REAL, tmp_path / "filled", silhouette=1.0)
    assert plain["body_iou"] < 0.66 and filled["body_iou"] >= 0.7
    assert filled["keypoint_error_median"] <= plain["keypoint_error_median"] + 0.002
