"""The PHOSA-like baseline of `bench pipeline` (Zhang et al., ECCV 2020, the paper's Table 1):
every frame alone, no network for the object, no temporal term.

1. **The object from its silhouette**: the template fitted to the object mask from several
   random rotations (PHOSA renders the mask differentiably from many starts and keeps the
   best), each start at the depth where the template covers the mask's area; the one with the
   lowest silhouette cost is kept. The silhouette term is the object stage's (person pixels
   do not count against the object: PHOSA's occlusion-aware mask loss).
2. **The human–object fit**: PHOSA's interaction loss pulls an object towards a hand whose 2D
   box overlaps the object's, each with a scale of its own. Here the template's size is
   known, so the object's depth stands and the human's scale moves: where a hand (the
   ``left_forearm`` / ``right_forearm`` part, the hand in CHORE's naming) projects into the
   object mask's box, the body is scaled about the camera (it projects the same) by the s
   that brings that hand nearest the fitted object's surface. The body is each frame's own,
   placed by its keypoints (the prefit's per-frame start); elsewhere s = 1.
A frame without an object mask takes the pose of the nearest frame with one.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vistracker_ros.body import PART_NAMES
from vistracker_ros.geometry import project
from vistracker_ros.joint_optimisation.evidence import FrameEvidence, MaskEvidence
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig, fit_object, template_samples
from vistracker_ros.joint_optimisation.run import empty_evidence, mask_translation

__all__ = ["PhosaLikeConfig", "fit_phosa_like", "hand_scale"]

HANDS = tuple(PART_NAMES.index(p) for p in ("left_forearm", "right_forearm"))


def _starts(template, rotations: np.ndarray, ev: FrameEvidence) -> np.ndarray:
    return np.stack([mask_translation(template, r, ev) for r in rotations])


def hand_scale(template, rotation: np.ndarray, translation: np.ndarray, mask: MaskEvidence, intrinsics,
               vertices: np.ndarray, parts: np.ndarray, scales: np.ndarray) -> float | None:
    """The human's scale s of one frame (of ``scales``, a grid) that brings its hands nearest the
    object (template at ``rotation``, ``translation``): of the hands projecting into the object
    mask's box, the mean distance from s·(hand vertices) to the nearest template sample. None
    when no hand projects there."""
    xs, ys = mask.coverage[:, 0], mask.coverage[:, 1]
    hands = []
    for part in HANDS:
        hand = vertices[parts == part]
        if len(hand):
            u, v = np.asarray(project(hand.mean(0, keepdims=True), intrinsics))[0]
            if xs.min() <= u <= xs.max() and ys.min() <= v <= ys.max():
                hands.append(hand)
    if not hands:
        return None
    tree = cKDTree(template_samples(template, 300) @ np.asarray(rotation).T + translation)
    hand = np.concatenate(hands)
    cost = [tree.query(s * hand)[0].mean() for s in scales]
    return float(scales[int(np.argmin(cost))])


@dataclass(frozen=True)
class PhosaLikeConfig:
    """The baseline's settings. 8 starts of 40 evaluations on 800 samples: 0.29 s a frame at 2
    threads, object translation 13.7 cm off (median, 30 frames of test000); 6 of 20 on 400:
    0.14 s, 20.2 cm."""

    starts: int = 8                  # random rotations per frame
    iterations: int = 40             # loss evaluations of each silhouette fit
    silhouette_samples: int = 800    # template samples the silhouette term projects
    seed: int = 0
    min_scale: float = 0.5           # the human's scales searched, in steps of scale_step
    max_scale: float = 2.0
    scale_step: float = 0.01

    @property
    def scales(self) -> np.ndarray:
        return np.arange(self.min_scale, self.max_scale + self.scale_step / 2, self.scale_step)

    def silhouette_stage(self) -> ObjectStageConfig:
        """The object stage with its silhouette term alone."""
        return replace(ObjectStageConfig(), w_field=0.0, w_accel=0.0, w_rotation=0.0, w_contact=0.0, w_touch=0.0,
                       iterations=self.iterations, silhouette_samples=self.silhouette_samples)


def fit_phosa_like(template, masks: list[tuple[np.ndarray | None, np.ndarray | None]], intrinsics,
                   body_vertices: np.ndarray, body_parts: np.ndarray, cfg: PhosaLikeConfig = PhosaLikeConfig(),
                   progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """T frames: ``masks`` (object mask, person mask) ((H, W) bool or None each), the body's
    vertices (T, V, 3) m in the camera frame and their parts (V,) → rotations (T, 3, 3),
    translations (T, 3) (template → camera), the human's scale per frame (T,) and whether each
    frame was fitted (T,) rather than copied from the nearest fitted frame. All frames without
    a mask: NaN poses."""
    t = len(masks)
    rot, transl = np.full((t, 3, 3), np.nan), np.full((t, 3), np.nan)
    fitted, scale = np.zeros(t, bool), np.ones(t)
    rng = np.random.default_rng(cfg.seed)
    silhouette, scales = cfg.silhouette_stage(), cfg.scales
    for i, (obj, person) in enumerate(masks):
        mask = MaskEvidence.of(obj, person, seed=i)
        if mask is None:
            continue
        ev = replace(empty_evidence(intrinsics), visibility=1.0, mask=mask)   # the mask alone
        starts = Rotation.random(cfg.starts, random_state=rng.integers(2 ** 31)).as_matrix()
        # The starts side by side as frames of one fit: without temporal terms they do not interact.
        fit = fit_object(template, [ev] * cfg.starts, starts, _starts(template, starts, ev), cfg=silhouette)
        best = int(np.argmin(fit.info["silhouette_per_frame"]))
        rot[i], transl[i] = fit.rotation[best], fit.translation[best]
        s = hand_scale(template, rot[i], transl[i], mask, intrinsics, body_vertices[i], body_parts, scales)
        scale[i] = 1.0 if s is None else s
        fitted[i] = True
        if progress and (i + 1) % 50 == 0:
            progress(f"PHOSA-like: {i + 1}/{t} frames")
    done = np.flatnonzero(fitted)
    if len(done):
        nearest = done[np.abs(np.arange(t)[:, None] - done[None]).argmin(1)]
        rot, transl = rot[nearest], transl[nearest]
    return rot, transl, scale, fitted
