"""The paper's evaluation protocol (Sec. 4) over two results files.

Per window of frames (w=1: each frame alone; w=10: consecutive 10 s spans by stamp) one
Umeyama similarity is fitted on the stacked human and object vertices of all its frames
and applied to both; then Chamfer distances (10 000 area samples per mesh, both
directions summed, cm) are taken for human and object separately. Object rotation and
translation errors are measured in the camera frame without alignment.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import cKDTree

from vistracker_ros.body import BodyModel, BodyParams, create_body_model
from vistracker_ros.errors import VistrackerError
from vistracker_ros.evaluation.metrics import SurfaceSampler, acceleration_error_cm, chamfer_cm, v2v_cm
from vistracker_ros.geometry import umeyama
from vistracker_ros.objects import ObjectTemplate, load_template, rotation_angle_deg
from vistracker_ros.results import FrameResult, Results

__all__ = ["EvaluationError", "EvaluationReport", "evaluate", "format_table", "match_frames"]

log = logging.getLogger(__name__)


class EvaluationError(VistrackerError, ValueError):
    """Predictions and ground truth that cannot be compared."""


@dataclass
class EvaluationReport:
    metrics: dict[str, float | int]
    missing_frames: list[str] = field(default_factory=list)
    per_frame: dict[str, list[float]] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {**self.metrics, "missing_frames": self.missing_frames, "per_frame": self.per_frame}


def match_frames(pred: Results, gt: Results) -> tuple[list[tuple[int, FrameResult, FrameResult]], list[str]]:
    """Pair each valid ground-truth frame with its prediction, by stamp or by name, whichever
    pairs more frames (a BEHAVE folder name holds the time to the millisecond, a generated
    ground truth's stamp exactly, so a prediction stamped from the folder names matches by name).

    Returns (ground-truth index, gt frame, pred frame) triples and the names of ground-truth
    frames with no valid prediction.
    """
    by_stamp = {f.stamp_ns: f for f in pred.frames}
    by_name = {f.name: f for f in pred.frames}
    gt_frames = [f for f in gt.frames if f.valid and f.body is not None]
    use_stamps = (sum(f.stamp_ns in by_stamp for f in gt_frames) >= sum(f.name in by_name for f in gt_frames))
    pairs, missing = [], []
    for i, g in enumerate(gt_frames):
        p = by_stamp.get(g.stamp_ns) if use_stamps else by_name.get(g.name)
        if p is None or not p.valid or p.body is None:
            missing.append(g.name)
        else:
            pairs.append((i, g, p))
    return pairs, missing


def _pose_bodies(model: BodyModel, results: Results, frames: list[FrameResult], batch: int = 32) -> np.ndarray:
    """(N, V, 3) float32 camera-frame vertices."""
    stacked = results.stacked_body(frames)
    out = []
    with torch.no_grad():
        for s in range(0, len(frames), batch):
            params = BodyParams.from_numpy({k: v[s:s + batch] for k, v in stacked.items()})
            out.append(model(params).vertices.numpy())
    return np.concatenate(out) if out else np.zeros((0, 0, 3), np.float32)


def _object_vertices(template: ObjectTemplate, frames: list[FrameResult]) -> list[np.ndarray | None]:
    return [None if f.object_rotation is None else template.posed(f.object_rotation, f.object_translation)
            for f in frames]


def _windows(stamps: np.ndarray, seconds: float | None) -> np.ndarray:
    """Window index of each frame: one per frame (None) or consecutive spans of `seconds`."""
    if seconds is None:
        return np.arange(len(stamps))
    return np.floor((stamps - stamps[0]) / seconds + 1e-9).astype(np.int64)


def evaluate(
    pred: Results,
    gt: Results,
    window_seconds: float = 10.0,
    samples: int = 10_000,
    body_model: BodyModel | None = None,
    object_template: ObjectTemplate | None = None,
    prediction_seed: int = 0,
) -> EvaluationReport:
    """Compare predictions with ground truth; see the module docstring for the protocol.
    ``prediction_seed`` ≠ 0 draws the prediction's surface samples independently of the
    truth's (the same mesh then scores the metric's own sampling noise, not 0)."""
    if pred.body_model != gt.body_model:
        raise EvaluationError(f"prediction uses body model {pred.body_model!r}, ground truth {gt.body_model!r}")
    pairs, missing = match_frames(pred, gt)
    if missing:
        log.warning("prediction lacks %d of %d ground-truth frames (first: %s)", len(missing),
                    len(missing) + len(pairs), ", ".join(missing[:5]))
    if not pairs:
        raise EvaluationError("no frame of the prediction matches a valid ground-truth frame (by stamp or name)")
    model = body_model or create_body_model(gt.body_model, "full")
    if gt.object_spec is None:
        raise EvaluationError("ground truth names no object category or template")
    template = object_template or load_template(gt.object_spec)

    gt_frames = [g for _, g, _ in pairs]
    pred_frames = [p for _, _, p in pairs]
    order = np.array([i for i, _, _ in pairs])
    stamps = np.array([g.stamp for g in gt_frames])
    h_gt, h_pred = _pose_bodies(model, gt, gt_frames), _pose_bodies(model, pred, pred_frames)
    o_gt, o_pred = _object_vertices(template, gt_frames), _object_vertices(template, pred_frames)
    has_obj = np.array([g is not None and p is not None for g, p in zip(o_gt, o_pred)])

    human_sampler = SurfaceSampler(model.faces.numpy(), samples)
    object_sampler = SurfaceSampler(template.faces, samples)
    n = len(pairs)
    # Samples of each mesh once per frame; an alignment moves the prediction's samples with it.
    pred_seed = [int(order[k]) + 1_000_003 * prediction_seed for k in range(n)]
    hs_pred = [human_sampler.sample(h_pred[k], seed=pred_seed[k]) for k in range(n)]
    hs_tree = [cKDTree(human_sampler.sample(h_gt[k], seed=int(order[k]))) for k in range(n)]
    os_pred = [object_sampler.sample(o_pred[k], seed=pred_seed[k]) if has_obj[k] else None for k in range(n)]
    os_tree = [cKDTree(object_sampler.sample(o_gt[k], seed=int(order[k]))) if has_obj[k] else None for k in range(n)]

    metrics: dict[str, float | int] = {}
    per_frame: dict[str, list[float]] = {}
    for tag, seconds in (("w1", None), ("w10", window_seconds)):
        win = _windows(stamps, seconds)
        smpl_cd, obj_cd = np.full(n, np.nan), np.full(n, np.nan)
        smpl_v2v, obj_v2v = np.full(n, np.nan), np.full(n, np.nan)
        aligned_h = np.empty_like(h_pred)
        for w in np.unique(win):
            idx = np.flatnonzero(win == w)
            src = [h_pred[k] for k in idx] + [o_pred[k] for k in idx if has_obj[k]]
            dst = [h_gt[k] for k in idx] + [o_gt[k] for k in idx if has_obj[k]]
            sim = umeyama(np.concatenate(src), np.concatenate(dst))
            for k in idx:
                aligned_h[k] = sim.apply(h_pred[k])
                smpl_cd[k] = chamfer_cm(sim.apply(hs_pred[k]), hs_tree[k].data, hs_tree[k])
                smpl_v2v[k] = v2v_cm(aligned_h[k], h_gt[k])
                if has_obj[k]:
                    obj_cd[k] = chamfer_cm(sim.apply(os_pred[k]), os_tree[k].data, os_tree[k])
                    obj_v2v[k] = v2v_cm(sim.apply(o_pred[k]), o_gt[k])
        metrics[f"smpl_cd_{tag}"] = float(np.mean(smpl_cd))
        metrics[f"obj_cd_{tag}"] = float(np.nanmean(obj_cd)) if has_obj.any() else float("nan")
        metrics[f"smpl_v2v_{tag}"] = float(np.mean(smpl_v2v))
        metrics[f"obj_v2v_{tag}"] = float(np.nanmean(obj_v2v)) if has_obj.any() else float("nan")
        per_frame[f"smpl_cd_{tag}"] = smpl_cd.round(4).tolist()
        per_frame[f"obj_cd_{tag}"] = obj_cd.round(4).tolist()
        if tag == "w10":
            # Acceleration over runs of consecutive ground-truth frames inside one window.
            accel = []
            for k in range(1, n - 1):
                if order[k + 1] - order[k - 1] == 2 and win[k - 1] == win[k + 1]:
                    accel.append(acceleration_error_cm(aligned_h[k - 1:k + 2], h_gt[k - 1:k + 2])[0])
            metrics["accel"] = float(np.mean(accel)) if accel else float("nan")

    if has_obj.any():
        r_gt = np.stack([g.object_rotation for g, o in zip(gt_frames, has_obj) if o])
        r_pred = np.stack([p.object_rotation for p, o in zip(pred_frames, has_obj) if o])
        t_gt = np.stack([g.object_translation for g, o in zip(gt_frames, has_obj) if o])
        t_pred = np.stack([p.object_translation for p, o in zip(pred_frames, has_obj) if o])
        metrics["obj_rot_deg"] = float(rotation_angle_deg(r_gt, r_pred).mean())
        metrics["obj_rot_sym_deg"] = float(template.symmetry.error_deg(r_gt, r_pred).mean())
        metrics["obj_transl_cm"] = float(100.0 * np.linalg.norm(t_pred - t_gt, axis=1).mean())
    else:
        metrics.update(obj_rot_deg=float("nan"), obj_rot_sym_deg=float("nan"), obj_transl_cm=float("nan"))
    metrics["frames"] = n
    metrics["frames_without_object"] = int(n - has_obj.sum())
    metrics["missing"] = len(missing)
    metrics["window_seconds"] = window_seconds
    per_frame["names"] = [g.name for g in gt_frames]
    return EvaluationReport(metrics=metrics, missing_frames=missing, per_frame=per_frame)


def format_table(report: EvaluationReport, method: str = "prediction") -> str:
    """The layout of the paper's Table 1, then the extra errors (units: cm, degrees)."""
    m = report.metrics
    w = m["window_seconds"]
    n = max(14, len(method))  # the method column fits the whole name
    lines = [
        f"{'':{n}s} | {'Align w=1':^17s} | {f'Align w={w:g}':^17s}",
        f"{'Method':{n}s} | {'SMPL':>8s} {'Obj.':>8s} | {'SMPL':>8s} {'Obj.':>8s}",
        "-" * (n + 42),
        f"{method:{n}s} | {m['smpl_cd_w1']:8.2f} {m['obj_cd_w1']:8.2f} | {m['smpl_cd_w10']:8.2f} {m['obj_cd_w10']:8.2f}",
        "",
        f"v2v (cm)           w=1: SMPL {m['smpl_v2v_w1']:.2f}  Obj. {m['obj_v2v_w1']:.2f}   "
        f"w={w:g}: SMPL {m['smpl_v2v_w10']:.2f}  Obj. {m['obj_v2v_w10']:.2f}",
        f"object rotation    {m['obj_rot_deg']:.2f} deg  (symmetry-aware {m['obj_rot_sym_deg']:.2f} deg)",
        f"object translation {m['obj_transl_cm']:.2f} cm",
        f"acceleration       {m['accel']:.3f} cm/frame^2 (SMPL vertices, w={w:g} alignment)",
        f"frames             {m['frames']} evaluated, {m['missing']} missing from the prediction, "
        f"{m['frames_without_object']} without an object pose",
    ]
    return "\n".join(lines)
