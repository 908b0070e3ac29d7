"""SIF-Net's training set: per frame, the network's inputs and its labels, computed once.

For every ``every``-th frame of each sequence of a split: the crop and its encoder
features (cached only for the frozen encoder; the crop itself otherwise), the SMPL-T
triplane, and ``points`` labelled query points. The conditioning body is the prefit's fit
of the frame when ``pred`` holds it (``vistracker bench prefit`` writes them), else the
ground truth perturbed like the prefit's errors (``perturb_like_prefit``). The floor is found
under the conditioning bodies' feet (``sifnet.floor.body_floor``, with the sequence's camera
pitch where info.json gives it), as at test time under the SMPL-T bodies. The labels are
in the conditioning body's frame: the ground-truth scene is moved so that its body centre
lands on the conditioning one, so SIF-Net learns the object relative to the body it is
given, as at test time.

One ``.npz`` per sequence under the cache folder; a re-run skips the finished ones.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from vistracker_ros.body import BodyParams, create_body_model
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.objects import Symmetry, load_template
from vistracker_ros.results import load_results
from vistracker_ros.sifnet.floor import body_floor, foot_vertices
from vistracker_ros.sifnet.inputs import CROP, FramePreparer, MeshSampler, SifNetInputError
from vistracker_ros.sifnet.labels import SurfaceSamples, sample_queries
from vistracker_ros.sifnet.model import NO_FLOOR

__all__ = ["CACHE_VERSION", "build_cache", "load_cache", "nearest_members", "perturb_like_prefit"]

CACHE_VERSION = 2   # 2: the floor under the conditioning bodies


def nearest_members(rotations: torch.Tensor, reference: torch.Tensor, symmetry: Symmetry) -> torch.Tensor:
    """Each of the rotations (N, 3, 3) replaced by the member of its symmetry class nearest the
    reference ((N, 3, 3), or (3, 3) for all), measured as the rotation loss measures (its M)."""
    g, m = (torch.from_numpy(a) for a in symmetry.equivalents())
    members = rotations[:, None] @ g[None]                                          # (N, G, 3, 3)
    reference = reference.expand(len(rotations), 3, 3)
    best = ((members - reference[:, None]) @ m).pow(2).sum((-1, -2)).argmin(1)
    return members[torch.arange(len(rotations)), best]


def perturb_like_prefit(body: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Ground-truth bodies (T frames, BodyParams arrays) with the prefit's kind of errors: the
    whole track nearer or farther along the rays (monocular scale, ~8 % of the depth), joint
    angles and orientation off by a few degrees, another shape, a little jitter per frame."""
    t = len(body["transl"])
    scale = float(np.exp(rng.normal(0.0, 0.08)))
    out = {k: np.array(v, np.float32) for k, v in body.items()}
    out["transl"] = (body["transl"] * scale + rng.normal(0, 0.01, (t, 3))).astype(np.float32)
    jitter = Rotation.from_rotvec(rng.normal(0, 0.08, (t * body["body_pose"].shape[1], 3)))
    pose = Rotation.from_rotvec(body["body_pose"].reshape(-1, 3)) * jitter
    out["body_pose"] = pose.as_rotvec().reshape(body["body_pose"].shape).astype(np.float32)
    out["global_orient"] = (Rotation.from_rotvec(rng.normal(0, 0.05, (t, 3))) *
                            Rotation.from_rotvec(body["global_orient"])).as_rotvec().astype(np.float32)
    out["shape"] = np.clip(body["shape"] + rng.normal(0, 0.08, body["shape"].shape[-1]), 0, 1).astype(np.float32)
    return out


class _Labeller:
    """Ground-truth surfaces of one sequence and the labelled query points of its frames."""

    def __init__(self, full_model, template, points: int, ray_share: float = 0.0) -> None:
        self.model, self.template, self.points, self.ray_share = full_model, template, points, ray_share
        self.faces = full_model.faces.numpy()
        with torch.no_grad():
            rest = full_model(full_model.rest_params()).vertices[0].numpy()
        self.body_sampler = MeshSampler(full_model.faces.numpy(), rest, 40000, seed=1)
        self.body_parts = full_model.vertex_parts.numpy()[full_model.faces.numpy()[self.body_sampler.face, 0]]
        mesh = template.mesh()
        self.obj_sampler = MeshSampler(template.faces, template.vertices, 20000, seed=2)
        self.obj_area = float(mesh.area)
        self.obj_local = self.obj_sampler.points(template.vertices)
        self.obj_normals = self.obj_sampler.normals(template.vertices)

    def __call__(self, rng, gt_vertices, obj_r, obj_t, shift, centre):
        body_pts = self.body_sampler.points(gt_vertices) + shift
        tri = gt_vertices[self.faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        body = SurfaceSamples(body_pts, self.body_sampler.normals(gt_vertices), float(area), self.body_parts)
        obj = SurfaceSamples(self.obj_local @ obj_r.T + obj_t + shift, self.obj_normals @ obj_r.T, self.obj_area)
        q = sample_queries(rng, body.points, obj.points, centre, self.points, on_rays=self.ray_share)
        udf_h, idx = body.distance(q)
        udf_o, _ = obj.distance(q)
        parts = body.labels[idx]
        far = idx < 0
        if far.any():  # points far from the body: the part of the nearest of every 20th sample
            parts[far] = body.labels[::20][cKDTree(body.points[::20]).query(q[far])[1]]
        return q, udf_h, udf_o, parts


def prepare_sequence(seq_dir: Path, encoder, preparer: FramePreparer, full_model, every: int, points: int, seed: int,
                     pred: Path | None = None, ray_share: float = 0.0) -> dict[str, np.ndarray]:
    """The training arrays of one sequence (see ``load_cache`` for the keys); ``ray_share``: of
    the query points, those on the object's rays (``labels.sample_queries``' ``on_rays``)."""
    seq = BehaveSequence(seq_dir)
    gt = seq.ground_truth()
    if gt is None:
        raise FileNotFoundError(f"{seq_dir}: no gt.json (SIF-Net trains on generated or annotated sequences)")
    template = load_template(seq.object_template or seq.object_category)
    rng = np.random.default_rng([seed, int.from_bytes(seq_dir.name.encode()[-8:], "little")])
    frames = [i for i in range(0, len(gt.frames), every) if gt.frames[i].valid]
    if pred is not None:
        fits = load_results(pred / seq_dir.name / "results.json")
        by_name = {f.name: f for f in fits.frames if f.valid and f.body}
        frames = [i for i in frames if gt.frames[i].name in by_name]
    gt_body = gt.stacked_body([gt.frames[i] for i in frames])
    if pred is not None:
        cond = fits.stacked_body([by_name[gt.frames[i].name] for i in frames])
    else:
        cond = perturb_like_prefit(gt_body, rng)
    gt_vertices = torch.cat([full_model(BodyParams.from_numpy({k: v[i:i + 32] for k, v in gt_body.items()})).vertices
                             for i in range(0, len(frames), 32)]).detach().numpy()
    cond_vertices = preparer.body_vertices(cond)
    # The sequence's every ``every``-th body at once (a stream's is found from 10 bodies on).
    feet = cond_vertices[:, foot_vertices(preparer.body_model.vertex_parts.numpy())]
    floor = body_floor(feet, seq.camera_pitch, min_frames=3)
    floor = np.asarray(NO_FLOOR, np.float32) if floor is None else floor.as_array()
    labeller = _Labeller(full_model, template, points, ray_share)
    sym_g, sym_m = template.symmetry.equivalents()
    k = seq.intrinsics
    out: dict[str, list] = {key: [] for key in ("maps0", "maps1", "crop", "masks", "triplane", "k", "box", "centre",
                                                "points", "udf_h", "udf_o", "parts", "rotation", "offset", "visibility", "floor")}
    for j, i in enumerate(frames):
        f, g = seq.frame(i), gt.frames[i]
        try:
            crop, masks, box = preparer.image(f.image, f.person_mask, f.object_mask)
        except SifNetInputError:
            continue
        centre = cond["transl"][j].astype(np.float64)
        shift = centre - g.body["transl"]
        q, udf_h, udf_o, parts = labeller(rng, gt_vertices[j], g.object_rotation, g.object_translation, shift, centre)
        if encoder.frozen:
            with torch.no_grad():
                maps = encoder(torch.from_numpy(crop[None, :3]))
            out["maps0"].append(maps[0][0].numpy().astype(np.float16))
            out["maps1"].append(maps[1][0].numpy().astype(np.float16))
        else:
            out["crop"].append(np.round(crop * 255).astype(np.uint8))
        out["masks"].append((masks * 255).round().astype(np.uint8))
        out["triplane"].append(preparer.triplane(cond_vertices[j], centre).astype(np.uint8))
        out["k"].append([k.fx, k.fy, k.cx, k.cy])
        out["box"].append([box.x0, box.y0, box.size])
        out["centre"].append(centre)
        out["points"].append(q)
        out["udf_h"].append(udf_h.astype(np.float16))
        out["udf_o"].append(udf_o.astype(np.float16))
        out["parts"].append(parts.astype(np.uint8))
        out["rotation"].append(g.object_rotation)
        out["offset"].append(g.object_translation - g.body["transl"])
        out["visibility"].append(g.object_visibility or 0.0)
        out["floor"].append(floor)
    arrays = {key: np.asarray(v, np.float32 if key in ("k", "box", "centre", "rotation", "offset", "visibility", "floor") else None)
              for key, v in out.items() if v}
    n = len(arrays["points"])
    arrays["sym_g"] = np.repeat(sym_g[None], n, 0)
    arrays["sym_m"] = np.repeat(sym_m[None], n, 0)
    return arrays


_worker: dict = {}


def _init(encoder_name: str, threads: int = 1) -> None:
    from vistracker_ros.sifnet.encoder import create_encoder

    if threads:
        torch.set_num_threads(threads)  # one process per core
    _worker["encoder"] = create_encoder(encoder_name, CROP).eval()
    _worker["preparer"] = FramePreparer(create_body_model("anny", "fitting"))
    _worker["full"] = create_body_model("anny", "full")


def _run(seq_dir: Path, out: Path, every: int, points: int, seed: int, pred: Path | None,
         ray_share: float = 0.0) -> tuple[int, float]:
    t = time.perf_counter()
    arrays = prepare_sequence(seq_dir, _worker["encoder"], _worker["preparer"], _worker["full"], every, points, seed, pred,
                              ray_share)
    tmp = out.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(out)
    return len(arrays["points"]), time.perf_counter() - t


def build_cache(split: Path, cache: Path, encoder: str = "lite0", every: int = 4, points: int = 4096, seed: int = 0,
                pred: Path | None = None, workers: int = 2, progress=print, ray_share: float = 0.0) -> list[Path]:
    """Write SPLIT's training arrays under CACHE (one .npz per sequence), skipping finished ones.
    The folder keeps its settings in cache.json and refuses other settings."""
    import multiprocessing

    seqs = sorted(p.parent for p in split.glob("*/gt.json"))
    if not seqs:
        raise FileNotFoundError(f"{split}: no sequence folders with gt.json")
    settings = {"version": CACHE_VERSION, "encoder": encoder, "every": every, "points": points, "seed": seed,
                "pred": str(pred) if pred else None, "crop": CROP, "ray_share": ray_share}
    cache.mkdir(parents=True, exist_ok=True)
    meta = cache / "cache.json"
    if meta.exists() and json.loads(meta.read_text()) != settings:
        raise ValueError(f"{cache} holds SIF-Net data made with other settings ({meta}); use another folder")
    meta.write_text(json.dumps(settings))
    files = [cache / f"{s.name}.npz" for s in seqs]
    todo = [(s, f) for s, f in zip(seqs, files) if not f.exists()]
    if len(todo) < len(seqs):
        progress(f"{len(seqs) - len(todo)} of {len(seqs)} sequences already prepared in {cache}")
    if todo and workers <= 1:  # here, without worker processes
        _init(encoder, threads=0)
        for n, (s, f) in enumerate(todo, 1):
            frames, dt = _run(s, f, every, points, seed, pred, ray_share)
            progress(f"[{len(seqs) - len(todo) + n}/{len(seqs)}] {s.name}: {frames} frames in {dt:.1f} s")
    elif todo:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(max(1, min(workers, len(todo))), initializer=_init, initargs=(encoder,)) as pool:
            jobs = [(s, pool.apply_async(_run, (s, f, every, points, seed, pred, ray_share))) for s, f in todo]
            for n, (s, job) in enumerate(jobs, 1):
                frames, dt = job.get()
                progress(f"[{len(seqs) - len(todo) + n}/{len(seqs)}] {s.name}: {frames} frames in {dt:.1f} s")
    (cache / "done").touch()
    return files


def load_cache(files: list[Path]) -> dict[str, np.ndarray]:
    """All frames of the given sequence files, concatenated: maps0/maps1 (N, C, h, w) float16 or
    crop (N, 5, R, R) uint8; masks (N, 2, R/4, R/4) uint8; triplane (N, 3, 64, 64) uint8; k (N, 4);
    box (N, 3) crop x0, y0, size; centre (N, 3) conditioning body centre; points (N, P, 3); udf_h,
    udf_o (N, P) metres; parts (N, P); rotation (N, 3, 3); offset (N, 3) object centre − body
    centre; visibility (N,); floor (N, 5) up normal, offset, 1 where found (else zeros);
    sym_g (N, 8, 3, 3), sym_m (N, 3, 3)."""
    parts: dict[str, list] = {}
    for f in files:
        with np.load(f) as z:
            for key in z.files:
                parts.setdefault(key, []).append(z[key])
    if not parts:
        raise FileNotFoundError("no SIF-Net training files given")
    return {k: np.concatenate(v) for k, v in parts.items()}
