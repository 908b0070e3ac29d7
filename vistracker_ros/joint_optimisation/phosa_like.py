"""The PHOSA-like baseline of `bench pipeline` (Zhang et al., ECCV 2020, the paper's Table 1):
every frame alone, no network for the object, no temporal term.

1. **The object from its silhouette**: the template fitted to the object mask from several
   random rotations (PHOSA renders the mask differentiably from many starts and keeps the
   best), each start at the depth where the template covers the mask's area; the one with the
   lowest silhouette cost is kept. The silhouette term is the object stage's (person pixels
   do not count against the object: PHOSA's occlusion-aware mask loss).
2. **The human–object fit**: PHOSA's interaction loss pulls an object towards a hand whose 2D
   box overlaps the object's. Here a hand (the ``left_forearm`` / ``right_forearm`` part, which
   is the hand in CHORE's naming) whose projected centre lies in the object mask's box pulls
   the template samples that project nearest to it onto its vertices (the object stage's
   contact term), with the silhouette kept; the body stays as given. PHOSA also rescales the
   human and the object; here the template's size is known, and the body (the fixed-depth
   per-frame prefit, as CHORE-like's) is not rescaled.
A frame without an object mask takes the pose of the nearest frame with one.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from vistracker_ros.body import PART_NAMES
from vistracker_ros.geometry import project
from vistracker_ros.joint_optimisation.evidence import FrameEvidence, MaskEvidence
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig, fit_object, template_samples

__all__ = ["PhosaLikeConfig", "fit_phosa_like"]

HANDS = tuple(PART_NAMES.index(p) for p in ("left_forearm", "right_forearm"))


def _silhouette_only(cfg: ObjectStageConfig, iterations: int) -> ObjectStageConfig:
    return replace(cfg, w_field=0.0, w_accel=0.0, w_rotation=0.0, w_contact=0.0, iterations=iterations)


def _starts(template, rotations: np.ndarray, ev: FrameEvidence) -> np.ndarray:
    from vistracker_ros.joint_optimisation.run import mask_translation

    return np.stack([mask_translation(template, r, ev) for r in rotations])


def _hand_pull(template, rotation: np.ndarray, translation: np.ndarray, ev: FrameEvidence,
               vertices: np.ndarray, parts: np.ndarray, nearest: int) -> FrameEvidence | None:
    """The evidence of the interaction term for one frame: for each hand projecting into the
    object mask's box, the ``nearest`` template samples in the image paired with its vertices
    (as SIF-Net's contacts would be); None when no hand does."""
    k, mask = ev.intrinsics, ev.mask
    xs, ys = mask.coverage[:, 0], mask.coverage[:, 1]
    box = (xs.min(), ys.min(), xs.max(), ys.max())
    samples = template_samples(template, 300) @ rotation.T + translation
    uv_samples = np.asarray(project(samples, k))
    obj_pts, obj_parts, body_pts, body_parts = [], [], [], []
    for part in HANDS:
        hand = vertices[parts == part]
        if not len(hand):
            continue
        centre = np.asarray(project(hand.mean(0, keepdims=True), k))[0]
        if not (box[0] <= centre[0] <= box[2] and box[1] <= centre[1] <= box[3]):
            continue
        pick = np.argsort(np.linalg.norm(uv_samples - centre, axis=1))[:nearest]
        obj_pts.append(samples[pick])
        obj_parts.append(np.full(len(pick), part))
        body_pts.append(hand)
        body_parts.append(np.full(len(hand), part))
    if not obj_pts:
        return None
    obj_pts, body_pts = np.concatenate(obj_pts).astype(np.float32), np.concatenate(body_pts).astype(np.float32)
    # Distances 0 on both sides: every listed point is in contact (the contact term's sets).
    return FrameEvidence(1.0, obj_pts, np.zeros(len(obj_pts), np.float32), np.concatenate(obj_parts).astype(np.int64),
                         body_pts, np.zeros(len(body_pts), np.float32), np.concatenate(body_parts).astype(np.int64),
                         mask, k)


class PhosaLikeConfig:
    """The baseline's settings: random starts per frame and evaluations of each fit."""

    def __init__(self, starts: int = 8, iterations: int = 40, contact_iterations: int = 30, nearest: int = 20,
                 seed: int = 0, stage: ObjectStageConfig = ObjectStageConfig()) -> None:
        self.starts, self.iterations, self.contact_iterations = starts, iterations, contact_iterations
        self.nearest, self.seed, self.stage = nearest, seed, stage


def fit_phosa_like(template, masks: list[tuple[np.ndarray | None, np.ndarray | None]], intrinsics,
                   body_vertices: np.ndarray, body_parts: np.ndarray, cfg: PhosaLikeConfig = PhosaLikeConfig(),
                   progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """T frames: ``masks`` (object mask, person mask) ((H, W) bool or None each), the body's
    vertices (T, V, 3) m in the camera frame and their parts (V,) → rotations (T, 3, 3),
    translations (T, 3) (template → camera) and whether each frame was fitted (T,) rather
    than copied from the nearest fitted frame. All frames without a mask: NaN poses."""
    t = len(masks)
    rot, transl = np.full((t, 3, 3), np.nan), np.full((t, 3), np.nan)
    fitted = np.zeros(t, bool)
    rng = np.random.default_rng(cfg.seed)
    silhouette = _silhouette_only(cfg.stage, cfg.iterations)
    pull = replace(silhouette, w_contact=cfg.stage.w_contact, iterations=cfg.contact_iterations, contact_rounds=1)
    for i, (obj, person) in enumerate(masks):
        mask = MaskEvidence.of(obj, person, seed=i)
        if mask is None:
            continue
        ev = FrameEvidence(1.0, np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64),
                           np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), mask, intrinsics)
        starts = Rotation.random(cfg.starts, random_state=rng.integers(2 ** 31)).as_matrix()
        # The starts side by side as frames of one fit: without temporal terms they do not interact.
        fit = fit_object(template, [ev] * cfg.starts, starts, _starts(template, starts, ev), cfg=silhouette)
        best = int(np.argmin(fit.info["silhouette_per_frame"]))
        rot[i], transl[i] = fit.rotation[best], fit.translation[best]
        contact = _hand_pull(template, rot[i], transl[i], ev, body_vertices[i], body_parts, cfg.nearest)
        if contact is not None:
            fit = fit_object(template, [contact], rot[i:i + 1], transl[i:i + 1], cfg=pull)
            rot[i], transl[i] = fit.rotation[0], fit.translation[0]
        fitted[i] = True
        if progress and (i + 1) % 50 == 0:
            progress(f"PHOSA-like: {i + 1}/{t} frames")
    done = np.flatnonzero(fitted)
    if len(done):
        nearest = done[np.abs(np.arange(t)[:, None] - done[None]).argmin(1)]
        rot, transl = rot[nearest], transl[nearest]
    return rot, transl, fitted
