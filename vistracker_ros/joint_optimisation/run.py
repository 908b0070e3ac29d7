"""The joint optimisation over a sequence: windows of the object stage after HVOP-Net, and the
body rescaled by the SMPL-T world's fitted scale."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vistracker_ros.body import BodyModel, BodyParams
from vistracker_ros.joint_optimisation.evidence import FrameEvidence
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig, fit_object
from vistracker_ros.results import FrameResult, Results

__all__ = ["BATCH_WINDOW", "ObjectInit", "empty_evidence", "fit_object_windows", "object_init", "scale_body",
           "joint_results"]

BATCH_WINDOW = 96   # frames per window of the batch optimisation, as the authors' code


@dataclass
class ObjectInit:
    """The object stage's start: rotation (T, 3, 3) (HVOP-Net's), translation (T, 3) (SIF-Net's,
    interpolated over frames without a pose), visibility (T,) (SIF-Net's, 0 without a pose)."""

    rotation: np.ndarray
    translation: np.ndarray
    visibility: np.ndarray


def object_init(raw: Results, infill) -> ObjectInit | None:
    """From SIF-Net's per-frame results (``sifnet.benchmark.predict_sequence``) and an infiller
    (``hvop.HVOPInfill``, or None for SIF-Net's rotations as they are); None when no frame has a pose."""
    import roma

    from vistracker_ros.hvop.infill import ObjectTrack
    from vistracker_ros.sifnet.benchmark import filled_rotations

    rot, vis = filled_rotations(raw)
    if rot is None:
        return None
    has = np.array([f.object_translation is not None for f in raw.frames])
    idx = np.flatnonzero(has)
    transl = np.zeros((len(raw.frames), 3))
    for c in range(3):
        transl[:, c] = np.interp(np.arange(len(raw.frames)), idx, [raw.frames[i].object_translation[c] for i in idx])
    if infill is not None:
        body = raw.stacked_body()
        aa = np.concatenate([body["global_orient"][:, None], body["body_pose"]], 1)
        body_rot = roma.rotvec_to_rotmat(torch.from_numpy(aa.astype(np.float64))).numpy()
        rot = infill(ObjectTrack(body_rot, body["transl"], rot, vis))
    return ObjectInit(np.asarray(rot, float), transl, vis)


def empty_evidence(intrinsics) -> FrameEvidence:
    """A frame SIF-Net said nothing about (no body, no masks): only the temporal terms hold it."""
    z3, z = np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    return FrameEvidence(0.0, z3, z, np.zeros(0, np.int64), z3, z, np.zeros(0, np.int64), None, intrinsics)


def fit_object_windows(template, evidence: list[FrameEvidence], init: ObjectInit,
                       cfg: ObjectStageConfig = ObjectStageConfig(), window: int = BATCH_WINDOW,
                       progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch object stage: consecutive windows of ``window`` frames, each continuing the
    acceleration from the two frames before it and starting k from the window before.
    Returns rotations (T, 3, 3), translations (T, 3) and each frame's scale k (T,)."""
    n = len(evidence)
    rot, transl, scale = init.rotation.copy(), init.translation.copy(), np.ones(n)
    k = 1.0
    for start in range(0, n, window):
        end = min(n, start + window)
        context = (rot[max(0, start - 2):start], transl[max(0, start - 2):start]) if start else None
        fit = fit_object(template, evidence[start:end], init.rotation[start:end], init.translation[start:end],
                         cfg=cfg, context=context, scale=k)
        rot[start:end], transl[start:end], scale[start:end] = fit.rotation, fit.translation, fit.scale
        k = fit.scale
        if progress:
            progress(f"object stage: frames {start}–{end - 1}, k {fit.scale:.3f}, {fit.info['seconds']:.1f} s")
    return rot, transl, scale


def scale_body(model: BodyModel, body: dict[str, np.ndarray], k: float, iterations: int = 60) -> dict[str, np.ndarray]:
    """T bodies (BodyParams arrays sharing one shape) k times larger and farther from the camera,
    which projects to the same image: the root translation times k, and the shape whose rest
    body best matches k times the given one (least squares over the vertices, root-centred)."""
    if abs(k - 1.0) < 1e-4:
        return {key: np.array(v) for key, v in body.items()}
    shape0 = torch.as_tensor(np.asarray(body["shape"][0]), dtype=torch.float32)[None]
    rest = model.rest_params(1)

    def vertices(shape):
        out = model(BodyParams(rest.global_orient, rest.body_pose, rest.transl, shape)).vertices[0]
        return out - out.mean(0)

    with torch.no_grad():
        target = k * vertices(shape0)
    logit = torch.logit(shape0.clamp(1e-3, 1 - 1e-3)).clone().requires_grad_(True)
    opt = torch.optim.LBFGS([logit], max_iter=iterations, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = (vertices(torch.sigmoid(logit)) - target).pow(2).sum(-1).mean()
        loss.backward()
        return loss

    opt.step(closure)
    out = {key: np.array(v) for key, v in body.items()}
    out["shape"] = np.repeat(torch.sigmoid(logit).detach().numpy(), len(body["transl"]), 0).astype(np.float32)
    out["transl"] = (np.asarray(body["transl"]) * k).astype(np.float32)
    return out


def joint_results(prefit: Results, raw: Results, rotation: np.ndarray, translation: np.ndarray, scale: np.ndarray,
                  model: BodyModel | None) -> Results:
    """The final results: the prefit's bodies scaled by their window's k (``model`` None: as
    they are), the object poses, SIF-Net's visibility; frames the prefit had not tracked stay
    not valid."""
    out = Results(body_model=prefit.body_model, object_category=raw.object_category,
                  object_template=raw.object_template, fps=raw.fps)
    bodies = prefit.stacked_body()
    if model is not None:
        for k in np.unique(scale):
            sel = np.flatnonzero(scale == k)
            scaled = scale_body(model, {key: v[sel] for key, v in bodies.items()}, float(k))
            for key in bodies:
                bodies[key][sel] = scaled[key]
    for i, (f, r) in enumerate(zip(prefit.frames, raw.frames)):
        out.frames.append(FrameResult(name=f.name, stamp_ns=f.stamp_ns, valid=f.valid,
                                      body={key: bodies[key][i] for key in bodies},
                                      object_rotation=rotation[i], object_translation=translation[i],
                                      object_visibility=r.object_visibility))
    return out
