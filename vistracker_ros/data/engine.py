"""The data engine: generate interaction sequences in the BEHAVE layout, and the benchmark splits.

generate_sequence: scene spec → program plan → world interaction (IK contacts) → camera
frame → per frame render, masks, visibility, detector keypoints, contact labels → files.
Deterministic from the spec's seed.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.body import BodyParams, create_body_model
from vistracker_ros.body.parts import PART_NAMES
from vistracker_ros.data.behave import SequenceWriter, frame_name
from vistracker_ros.data.detector import DetectorNoise
from vistracker_ros.data.ik import HandIK
from vistracker_ros.data.interaction import Interaction, body_front, realise
from vistracker_ros.data.programs import PROGRAMS, Context, programs_for
from vistracker_ros.data.render import ID_BODY, ID_OBJECT, Mesh, Renderer
from vistracker_ros.data.scene import (SPLITS, SceneSpec, camera_pose, intrinsics_for, room_meshes,
                                       sample_scene, split_pool)
from vistracker_ros.geometry import project
from vistracker_ros.objects import CATEGORIES, build_category
from vistracker_ros.objects.contacts import find_contacts
from vistracker_ros.objects.surface import SurfaceDistance
from vistracker_ros.results import FrameResult, Results, save_results

__all__ = ["Engine", "benchmark_plan", "summarise"]

log = logging.getLogger(__name__)

_VIS_BINS = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0001)
_CLOTHES = {"head": "skin", "left_forearm": "skin", "right_forearm": "skin", "left_midarm": "skin",
            "right_midarm": "skin", "left_upperarm": "shirt", "right_upperarm": "shirt", "torso": "shirt",
            "upper_left_leg": "pants", "upper_right_leg": "pants", "left_leg": "pants", "right_leg": "pants",
            "left_foot": "shoes", "right_foot": "shoes"}


@dataclass
class CameraSequence:
    """An interaction seen by its camera: body parameters (BodyParams fields, T frames) and
    object poses (T, 3, 3), (T, 3) in the OpenCV camera frame, with the camera."""

    params: dict[str, np.ndarray]
    object_rotation: np.ndarray
    object_translation: np.ndarray
    intrinsics: object
    world_to_camera: tuple[np.ndarray, np.ndarray]
    centre_xz: np.ndarray
    interaction: Interaction
    surface: SurfaceDistance


class Engine:
    """Holds the body models and (with ``render``) the renderer for one image size.

    Output is bit-identical across runs at the same torch thread count (float sums differ
    between thread counts, and the IK carries such differences forward); the CLI's worker
    processes run one thread each, so its output does not depend on ``--workers``.
    """

    def __init__(self, width: int = 640, height: int = 480, render: bool = True) -> None:
        self.width, self.height = width, height
        self.full = create_body_model("anny", "full")
        self.fitting = create_body_model("anny", "fitting")
        self.ik = HandIK(self.fitting)
        self.renderer = Renderer(width, height) if render else None
        self.detector = DetectorNoise()
        self._parts = self.full.vertex_parts.numpy()
        self._faces = self.full.faces.numpy()
        self._hands = [np.flatnonzero(self._parts == PART_NAMES.index(f"{s}_forearm")) for s in ("left", "right")]

    def _body_colors(self, spec: SceneSpec, rng) -> np.ndarray:
        part_color = np.array([spec.colors[_CLOTHES[p]] for p in PART_NAMES])
        return np.clip(part_color[self._parts] * rng.uniform(0.95, 1.05, (len(self._parts), 1)), 0, 1)

    def interaction(self, spec: SceneSpec, frames: int, fps: float) -> tuple[Interaction, object]:
        rng = np.random.default_rng(spec.seed)
        template = build_category(spec.category)
        shape = np.asarray(spec.shape, np.float32)
        ctx = Context(rng, template, frames, fps, body_front=body_front(self.fitting, shape))
        plan = PROGRAMS[spec.program].build(ctx).fit(frames)
        surface = SurfaceDistance(template)
        return realise(plan, self.fitting, shape, np.asarray(spec.style), template, surface, self.ik,
                       output_model=self.full), surface

    def camera_sequence(self, spec: SceneSpec, frames: int, fps: float = 30.0) -> CameraSequence:
        """The scene's interaction in its camera's frame."""
        inter, surface = self.interaction(spec, frames, fps)
        centre = inter.params["transl"][:, [0, 2]].mean(0)
        engaged = inter.hand_weight.max(1) > 0.5
        heading = inter.params["global_orient"][engaged if engaged.any() else slice(None)]
        forward = Rotation.from_rotvec(heading).apply([0.0, 0.0, 1.0]).mean(0)
        r_cw, t_cw = camera_pose(spec, centre, float(np.arctan2(forward[0], forward[2])))
        # World → camera: the body rotates about its root joint, so transl maps like a point.
        orient = Rotation.from_matrix(r_cw) * Rotation.from_rotvec(inter.params["global_orient"])
        params = dict(inter.params, global_orient=orient.as_rotvec().astype(np.float32),
                      transl=(inter.params["transl"] @ r_cw.T + t_cw).astype(np.float32))
        return CameraSequence(
            params=params, object_rotation=np.einsum("ij,tjk->tik", r_cw, inter.object_rotation),
            object_translation=inter.object_translation @ r_cw.T + t_cw,
            intrinsics=intrinsics_for(spec, self.width, self.height), world_to_camera=(r_cw, t_cw),
            centre_xz=centre, interaction=inter, surface=surface)

    def ground_truth(self, spec: SceneSpec, frames: int, fps: float = 30.0) -> Results:
        """The ground truth of a scene without rendering it (visibility unknown: None)."""
        seq = self.camera_sequence(spec, frames, fps)
        gt = Results(body_model="anny", object_category=spec.category, fps=fps)
        gt.frames = [_ground_truth_frame(seq, i, fps) for i in range(frames)]
        return gt

    def generate(self, spec: SceneSpec, out: Path, frames: int, fps: float = 30.0) -> dict:
        """Render and write one sequence; returns its statistics (also written to stats.json)."""
        if self.renderer is None:
            raise ValueError("this Engine was built with render=False")
        rng = np.random.default_rng([spec.seed, 1])
        template = build_category(spec.category)
        seq = self.camera_sequence(spec, frames, fps)
        inter, surface, params, k = seq.interaction, seq.surface, seq.params, seq.intrinsics
        obj_r, obj_t = seq.object_rotation, seq.object_translation
        r_cw, t_cw = seq.world_to_camera
        centre = seq.centre_xz
        self.renderer.set_static(room_meshes(spec, centre, r_cw, t_cw))
        light = r_cw @ np.asarray(spec.light_dir)
        body_colors = self._body_colors(spec, rng)
        obj_colors = np.clip(np.asarray(spec.colors["object"]) * rng.uniform(0.9, 1.1, (len(template.vertices), 1)), 0, 1)

        with torch.no_grad():
            bp = BodyParams.from_numpy(params)
            chunks = [self.full(BodyParams(*(getattr(bp, f)[i:i + 100] for f in ("global_orient", "body_pose", "transl", "shape"))))
                      for i in range(0, frames, 100)]
        vertices = np.concatenate([c.vertices.numpy() for c in chunks])
        kp3d = np.concatenate([self.full.keypoints(c, "body25").numpy() for c in chunks])
        uv = project(kp3d, k)
        speed = np.zeros(uv.shape[:2])
        speed[1:] = np.linalg.norm(np.diff(uv, axis=0), axis=-1)

        info = {
            "format": "behave", "generator": "vistracker data engine", "spec": spec.to_dict(),
            "intrinsics": k.to_dict(), "image_size": [self.width, self.height], "fps": fps,
            "object": {"category": spec.category, "template": None}, "body_model": "anny",
            "kinect": "k1", "frames": frames,
            # The camera's height above the floor (y = 0) and its optical axis' angle below the
            # horizon (degrees; it has no roll), as a robot's TF would give them.
            "camera_height": float(-(r_cw.T @ t_cw)[1]),
            "camera_pitch": float(np.degrees(np.arcsin(-r_cw[2, 1]))),
        }
        writer = SequenceWriter(out, info)
        gt = Results(body_model="anny", object_category=spec.category, fps=fps)
        stats = {"visibility": [], "hand_contact_cm": [], "penetration_cm": [], "contact_frames": 0}
        for i in range(frames):
            name = frame_name(i / fps)
            frame = self.renderer.render(k, [
                Mesh(vertices[i], self._faces, body_colors, ID_BODY),
                Mesh(template.posed(obj_r[i], obj_t[i]), template.faces, obj_colors, ID_OBJECT),
            ], light, spec.ambient)
            person = frame.ids == ID_BODY
            visible = frame.ids == ID_OBJECT
            full_px = int(frame.object_alone.sum())
            visibility = float(visible.sum()) / full_px if full_px else 0.0
            det, clean = self.detector(rng, uv[i], kp3d[i, :, 2], speed[i], frame.depth, frame.ids)
            writer.write_frame(name, frame.color, person, visible, frame.object_alone, det, clean)
            # Contacts, interpenetration and hand distances.
            contacts = find_contacts(vertices[i], self._parts, obj_r[i], obj_t[i], surface)
            d, contact_parts = contacts.signed, contacts.part_names()
            local = (vertices[i] - obj_t[i]) @ obj_r[i]
            stats["visibility"].append(visibility)
            stats["penetration_cm"].append(float(max(0.0, -d.min())) * 100 if np.isfinite(d).any() else 0.0)
            for side, idx in enumerate(self._hands):
                if inter.hand_weight[i, side] >= 0.999:
                    # The hand's contact vertices: its 20 closest to the surface.
                    dh = np.sort(np.abs(surface.closest(local[idx])[0]))[:20]
                    stats["hand_contact_cm"].append(float(dh.max()) * 100)
            stats["contact_frames"] += int(bool(contact_parts))
            gt.frames.append(_ground_truth_frame(
                seq, i, fps, object_visibility=visibility,
                contacts={"parts": contact_parts, "phase": inter.phase[i],
                          "hands": [bool(inter.hand_weight[i, s] >= 0.999) for s in (0, 1)]}))
        save_results(gt, out / "gt.json")
        stats.update(frames=frames, category=spec.category, program=spec.program, split=spec.split)
        (out / "stats.json").write_text(json.dumps(stats))
        return stats

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.release()


def _ground_truth_frame(seq: CameraSequence, i: int, fps: float, **extra) -> FrameResult:
    """Frame i of a camera sequence in the results format, named and stamped by its time."""
    return FrameResult(
        name=frame_name(i / fps), stamp_ns=int(round(i / fps * 1e9)),
        body={key: seq.params[key][i] for key in ("global_orient", "body_pose", "transl", "shape")},
        object_rotation=seq.object_rotation[i], object_translation=seq.object_translation[i], **extra)


@dataclass
class SequenceJob:
    name: str
    spec: SceneSpec
    frames: int


def synth_jobs(sequences: int, frames: int, seed: int, objects: list[str] | None = None) -> list[SequenceJob]:
    """``vistracker data synth``: objects and programs dealt round-robin, scenes from the seed."""
    cats = list(objects or CATEGORIES)
    pool = split_pool("synth", seed)
    jobs = []
    rng = np.random.default_rng([seed, 11])
    for i in range(sequences):
        cat = cats[i % len(cats)]
        progs = programs_for(cat)
        prog = progs[rng.integers(len(progs))]
        spec = sample_scene(seed * 100_003 + i, "synth", prog, cat, pool)
        jobs.append(SequenceJob(f"seq{i:04d}_{prog}_{cat}", spec, frames))
    return jobs


BENCHMARK_SCALES = {
    # split: (sequences, frames)
    "small": {"train": (4, 60), "val": (2, 60), "test": (3, 90)},
    "full": {"train": (80, 300), "val": (10, 300), "test": (20, 300)},
}


def benchmark_plan(scale: str, seed: int = 0) -> dict[str, list[SequenceJob]]:
    """Fixed splits; every (program, object) pair is dealt in turn so the test split covers all 20 objects."""
    pairs = [(p, c) for c in CATEGORIES for p in programs_for(c)]
    out = {}
    for split in SPLITS:
        n, frames = BENCHMARK_SCALES[scale][split]
        pool = split_pool(split, seed)
        rng = np.random.default_rng([seed, SPLITS.index(split), 3])
        # One sequence per object first (in a shuffled order), then random (program, object) pairs.
        order = rng.permutation(len(CATEGORIES))
        chosen = []
        for i in range(n):
            if i < len(CATEGORIES):
                cat = CATEGORIES[order[i]]
                prog = programs_for(cat)[rng.integers(len(programs_for(cat)))]
            else:
                prog, cat = pairs[rng.integers(len(pairs))]
            chosen.append(SequenceJob(f"{split}{i:03d}_{prog}_{cat}", sample_scene(i, split, prog, cat, pool), frames))
        out[split] = chosen
    return out


_worker_engine: Engine | None = None


def _worker_init(size: tuple[int, int]) -> None:
    global _worker_engine
    torch.set_num_threads(1)  # one process per core does better than threads here
    _worker_engine = Engine(*size)


def _worker_run(job: "SequenceJob", folder: Path) -> tuple[dict, float]:
    t = time.perf_counter()
    stats = _worker_engine.generate(job.spec, folder, job.frames)
    return stats, time.perf_counter() - t


def run_jobs(jobs: list[SequenceJob], out: Path, size: tuple[int, int] = (640, 480), workers: int = 2,
             progress: Callable[[str], None] = print) -> dict:
    """Generate the jobs not yet complete under ``out`` (a finished sequence has stats.json),
    one sequence per worker process at a time. Re-running resumes; results do not depend
    on the number of workers."""
    import multiprocessing

    stats, todo = {}, []
    for job in jobs:
        done = out / job.name / "stats.json"
        if done.exists():
            stats[job.name] = json.loads(done.read_text())
        else:
            todo.append(job)
    if len(stats):
        progress(f"{len(stats)} of {len(jobs)} sequences already there")
    t0 = time.perf_counter()
    frames = 0
    if todo:
        ctx = multiprocessing.get_context("spawn")  # a GL context must not cross a fork
        with ctx.Pool(max(1, min(workers, len(todo))), initializer=_worker_init, initargs=(size,)) as pool:
            pending = [(job, pool.apply_async(_worker_run, (job, out / job.name))) for job in todo]
            for n, (job, result) in enumerate(pending, 1):
                stats[job.name], dt = result.get()
                frames += job.frames
                vis = np.asarray(stats[job.name]["visibility"])
                progress(f"[{len(stats)}/{len(jobs)}] {job.name}: {job.frames} frames in {dt:.1f} s, "
                         f"visibility < 0.5 in {np.mean(vis < 0.5) * 100:.0f} % "
                         f"({frames / (time.perf_counter() - t0):.1f} frames/s overall)")
    return {"stats": {j.name: stats[j.name] for j in jobs}, "frames": frames, "seconds": time.perf_counter() - t0}


def summarise(stats: dict[str, dict]) -> dict:
    """Frames, objects, visibility histogram and contact statistics of a set of sequences."""
    vis = np.concatenate([np.asarray(s["visibility"]) for s in stats.values()]) if stats else np.zeros(0)
    hands = np.concatenate([np.asarray(s["hand_contact_cm"]) for s in stats.values()] + [np.zeros(0)])
    pen = np.concatenate([np.asarray(s["penetration_cm"]) for s in stats.values()]) if stats else np.zeros(0)
    hist, _ = np.histogram(vis, bins=_VIS_BINS)
    objects = sorted({s["category"] for s in stats.values()})
    return {
        "sequences": len(stats), "frames": int(len(vis)), "objects": objects, "num_objects": len(objects),
        "programs": sorted({s["program"] for s in stats.values()}),
        "visibility_bins": [round(b, 2) for b in _VIS_BINS[:-1]] + [1.0],
        "visibility_hist": hist.tolist(),
        "frac_visibility_lt_0.5": float(np.mean(vis < 0.5)) if len(vis) else 0.0,
        "frac_visibility_lt_0.2": float(np.mean(vis < 0.2)) if len(vis) else 0.0,
        "hand_contact_frames": int(len(hands)),
        "hand_contact_within_2cm": float(np.mean(hands <= 2.0)) if len(hands) else 0.0,
        "hand_contact_cm_median": float(np.median(hands)) if len(hands) else 0.0,
        "frac_penetration_lt_2cm": float(np.mean(pen < 2.0)) if len(pen) else 0.0,
        "penetration_cm_p95": float(np.percentile(pen, 95)) if len(pen) else 0.0,
    }
