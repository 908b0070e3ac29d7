"""The joint optimisation's body stage (Eq. 3) on a generated sequence: SIF-Net's human surface
pulls the bodies onto it, with the keypoints, the prior and the acceleration of Eq. 1."""
from __future__ import annotations

import numpy as np
import torch

from vistracker_ros.joint_optimisation.body_stage import BodyStageConfig, fit_body, human_targets
from vistracker_ros.joint_optimisation.evidence import FrameEvidence


def _surface_only(surface: np.ndarray, k) -> FrameEvidence:
    z3, z = np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    return FrameEvidence(0.0, z3, z, np.zeros(0, np.int64), z3, z, np.zeros(0, np.int64), None, k, surface)


def test_the_human_term_pulls_a_perturbed_body_onto_sif_nets_surface(generated, anny_prefit):
    from vistracker_ros.body import BodyParams
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit import PosePrior

    seq = BehaveSequence(generated[0])
    truth = BodyParams.from_numpy(seq.ground_truth().stacked_body())
    with torch.no_grad():
        surface = anny_prefit(truth).vertices.numpy()               # (T, V, 3): the field's zero set
    gen = torch.Generator().manual_seed(0)
    start = BodyParams(truth.global_orient, truth.body_pose + 0.15 * torch.randn(truth.body_pose.shape, generator=gen),
                       truth.transl + torch.tensor([0.03, -0.02, 0.0]), truth.shape)
    evidence = [_surface_only(s, seq.intrinsics) for s in surface]
    evidence[3] = None                                              # a frame SIF-Net said nothing about
    targets, weight = human_targets(evidence, surface.shape[1])
    assert targets.shape == surface.shape and weight.tolist() == [1.0] * 3 + [0.0] + [1.0] * (len(surface) - 4)
    kp, prior = seq.keypoints(), PosePrior.load()
    errors = {}
    for w in (0.0, BodyStageConfig().w_human):
        fitted, info = fit_body(anny_prefit, start, kp, seq.intrinsics, prior, evidence,
                                BodyStageConfig(w_human=w, iterations=60))
        with torch.no_grad():
            errors[w] = float((anny_prefit(fitted).vertices - torch.from_numpy(surface)).norm(dim=-1).mean())
        if w > 0:
            assert info["human_frames"] == len(surface) - 1
            assert info["human_after_m"] < 0.5 * info["human_before_m"], info
    assert errors[BodyStageConfig().w_human] < 0.7 * errors[0.0], errors
