"""The joint optimisation's body stage (paper Eq. 3), before the object stage.

The SMPL-T bodies refined against SIF-Net's human field, with the 2D keypoints, the pose prior
and the vertex acceleration: the prefit's sequence fit (Eq. 1, ``prefit.fit.fit_sequence``)
started from the prefit's bodies, with the human term added:

    λ_h Σ_i Σ_v min(‖v_i − s_iv‖, δ_h)

where s_iv is vertex v of frame i moved onto SIF-Net's predicted human surface by its surface
search (``FrameEvidence.body_surface``). The authors query the network at the vertices at
every step; near the start a vertex's distance to its moved self is the field's own distance
(to first order), at no network pass per step. Each target is its own vertex's, so the parts
stay where the body's are, which the paper's part term is there for.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from vistracker_ros.body import BodyModel, BodyParams
from vistracker_ros.fitting import Term
from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.joint_optimisation.evidence import FrameEvidence

__all__ = ["BodyStageConfig", "fit_body", "fit_body_results", "human_targets"]


@dataclass
class BodyStageConfig:
    """The body stage's weight and settings (Eq. 1's other weights: ``prefit.PrefitConfig``)."""

    w_human: float = 1000.0          # λ_h, on the frame's mean clamped distance, metres
    human_clamp: float = 0.05        # δ_h, metres: farther targets are the field's mistakes
    iterations: int = 100            # L-BFGS evaluations

    def to_dict(self) -> dict:
        return asdict(self)


def human_targets(evidence: list[FrameEvidence | None], vertex_count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """SIF-Net's human surface per frame: (T, V, 3) targets (metres, camera frame) and (T,)
    weights, 0 where a frame has none (no evidence, or no surface of ``vertex_count`` vertices)."""
    targets = torch.zeros(len(evidence), vertex_count, 3)
    weight = torch.zeros(len(evidence))
    for i, e in enumerate(evidence):
        if e is not None and e.body_surface is not None and len(e.body_surface) == vertex_count:
            targets[i] = torch.from_numpy(np.asarray(e.body_surface, np.float32))
            weight[i] = 1.0
    return targets, weight


def fit_body(model: BodyModel, prefit: BodyParams, keypoints: np.ndarray, intrinsics: CameraIntrinsics, prior,
             evidence: list[FrameEvidence | None], cfg: BodyStageConfig = BodyStageConfig(),
             prefit_cfg=None) -> tuple[BodyParams, dict]:
    """Eq. 3 over a sequence: the prefit's T bodies (``prefit``, BodyParams of T rows), their
    (T, K, 3) keypoints and SIF-Net's evidence of the same frames → T refined bodies and the
    fit's info (``fit_sequence``'s, with ``human_before_m`` / ``human_after_m``: the mean
    distance of the vertices to their targets over the frames that have them). Without a
    surface in any frame the prefit's bodies come back as they are."""
    from vistracker_ros.prefit.fit import PrefitConfig, fit_sequence

    prefit_cfg = PrefitConfig() if prefit_cfg is None else prefit_cfg
    vertices = torch.arange(len(model.vertex_parts))
    targets, weight = human_targets(evidence, len(vertices))

    def distances(body, out) -> torch.Tensor:           # (T, V) metres
        return (body.points(out, vertices) - targets).norm(dim=-1)

    def human(p, body, out) -> torch.Tensor:
        return (weight * distances(body, out).clamp(max=cfg.human_clamp).mean(1)).sum()

    def mean_distance(params: BodyParams) -> float:
        with torch.no_grad():
            body = model.shaped(params.shape[0])
            d = distances(body, body(params.global_orient, params.body_pose, params.transl)).mean(1)
        return float((weight * d).sum() / weight.sum().clamp_min(1.0))

    if weight.sum() == 0:   # nothing from SIF-Net's human field: Eq. 1 again would only undo SmoothNet
        return prefit, {"human_frames": 0}
    # The prefit's floor plane stays in its bodies; a second one from these would pull them apart.
    params, info = fit_sequence(model, keypoints, intrinsics, prior, replace(prefit_cfg, ground_iterations=0),
                                init=prefit, iterations=cfg.iterations,
                                extra_terms=[Term("human field", cfg.w_human, human)])
    info.update(human_before_m=mean_distance(prefit), human_after_m=mean_distance(params),
                human_frames=int(weight.sum()))
    return params, info


def fit_body_results(prefit, keypoints: np.ndarray, intrinsics: CameraIntrinsics,
                     evidence: list[FrameEvidence | None], cfg: BodyStageConfig = BodyStageConfig()):
    """``fit_body`` on a sequence's prefit ``Results`` → the same results with the refined bodies; ``keypoints`` (T, K, 3) BODY_25 of the same frames."""
    from vistracker_ros.body import create_body_model
    from vistracker_ros.prefit import PosePrior

    model = create_body_model(prefit.body_model, "fitting_body")
    start = BodyParams.from_numpy(prefit.stacked_body())
    params, _ = fit_body(model, start, np.asarray(keypoints)[:len(prefit.frames)], intrinsics, PosePrior.load(),
                         evidence, cfg)
    return prefit.with_bodies(params.numpy())
