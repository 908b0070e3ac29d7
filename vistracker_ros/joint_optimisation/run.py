"""The joint optimisation over a sequence: windows of the object stage after HVOP-Net, and the
body rescaled by the SMPL-T world's fitted scale."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from vistracker_ros.body import BodyModel, BodyParams, scale_body
from vistracker_ros.geometry import fill_triangles
from vistracker_ros.joint_optimisation.evidence import FrameEvidence
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig, fit_object, prepare_template
from vistracker_ros.results import FrameResult, Results
from vistracker_ros.sifnet.floor import FloorPlane, FloorTracker, body_floor, foot_vertices

__all__ = ["BATCH_WINDOW", "ONLINE_ITERATIONS", "ONLINE_STRIDE", "ONLINE_WINDOW", "JointInput", "JointOutput",
           "JointStream", "ObjectInit", "ObjectStageStream",
           "empty_evidence", "evidence_floor", "fit_object_online", "fit_object_windows", "joint_results",
           "object_init"]

BATCH_WINDOW = 96   # frames per window of the batch optimisation, as the authors' code
# Online: every ONLINE_STRIDE new frames, the frames not yet published (at most ONLINE_WINDOW)
# are optimised, ONLINE_ITERATIONS evaluations, warm-started; the oldest are then published
# so that ONLINE_WINDOW − ONLINE_STRIDE stay for the next update.
ONLINE_WINDOW, ONLINE_STRIDE, ONLINE_ITERATIONS = 24, 8, 40


@dataclass
class ObjectInit:
    """The object stage's start: rotation (T, 3, 3) (HVOP-Net's), translation (T, 3) (SIF-Net's,
    interpolated over frames without a pose), visibility (T,) (SIF-Net's, 0 without a pose);
    first, the first frame with a SIF-Net pose: the frames before it have no object tracked yet
    (as in the graph, where HVOP-Net publishes nothing before it) and are not fitted."""

    rotation: np.ndarray
    translation: np.ndarray
    visibility: np.ndarray
    first: int = 0

    def tracked(self) -> "ObjectInit":
        """The frames from ``first`` on."""
        f = self.first
        return ObjectInit(self.rotation[f:], self.translation[f:], self.visibility[f:])


# A start whose depth the mask contradicts by more than this (relative) is moved to the mask's.
START_DEPTH_GAP = 0.25
START_MIN_VISIBILITY = 0.3
# From this SIF-Net visibility up the mask's depth is the start whatever SIF-Net's: on the
# validation split the mask's log-depth error (median) is 0.02 at visibility ≥ 0.95 and 0.05 at
# 0.85–0.95, SIF-Net's 0.20 and 0.12 there (an object lying off, away from the body, is where its
# field says least); below 0.7 SIF-Net's is the better (docs/joint_optimisation.md).
START_MASK_VISIBILITY = 0.85


def _silhouette_along_z(template, rotation: np.ndarray, cells: int = 200) -> tuple[float, np.ndarray]:
    """The template's silhouette along the z axis at ``rotation`` (orthographic), rasterised by
    pixel centres (``geometry.fill_triangles``: a hull would count a chair's gaps) with
    ``cells`` cells across its longer side: its area (m²) and its centroid (2,) in x, y (m,
    from the template's origin). At 200 the area is within 1 % of a raster 10 times finer
    (a chair, a keyboard, boxes) at a few milliseconds."""
    xy = (np.asarray(template.vertices) @ np.asarray(rotation).T)[:, :2]
    res = float((xy.max(0) - xy.min(0)).max()) / cells
    lo = xy.min(0) - res            # a cell of margin
    size = np.ceil((xy.max(0) - lo) / res).astype(int) + 1
    rows, cols = np.nonzero(fill_triangles((xy - lo) / res, template.faces, (size[1], size[0])))
    return float(len(rows)) * res * res, lo + res * (np.array([cols.mean(), rows.mean()]) + 0.5)


def mask_translation(template, rotation: np.ndarray, evidence: FrameEvidence, cells: int = 200) -> np.ndarray | None:
    """The translation (3,) m the object mask implies for the template at ``rotation``: its
    silhouette's centre on the ray through the mask's centre, at the depth where the template
    covers the mask's area over SIF-Net's visibility (the hidden part counted back). None
    without a mask or below START_MIN_VISIBILITY (too little of it to measure). ``cells``: the
    raster of that silhouette (``_silhouette_along_z``)."""
    from scipy.spatial.transform import Rotation

    mask, k = evidence.mask, evidence.intrinsics
    if mask is None or evidence.visibility < START_MIN_VISIBILITY or mask.area < 1:
        return None
    full = mask.area / min(1.0, evidence.visibility)
    ray = np.array([(mask.centre[0] - k.cx) / k.fx, (mask.centre[1] - k.cy) / k.fy, 1.0])
    d = ray / np.linalg.norm(ray)
    # Seen along its ray (a thin object's area changes fast with the angle); a patch of area A
    # there, off the optical axis by θ, covers f²·A / (z²·cos θ) pixels.
    to_ray = Rotation.align_vectors([[0.0, 0.0, 1.0]], [d])[0].as_matrix()
    area, centroid = _silhouette_along_z(template, to_ray @ np.asarray(rotation), cells)
    z = np.sqrt(k.fx * k.fy * area / (full * d[2]))
    # The mask's centre is the silhouette's, not the template origin's (its vertex mean: a
    # handle or a backrest pulls it off): on val000 the origin on that ray put a toolbox
    # resting on the floor 10 cm below it. Seen from this far the silhouette is near
    # orthographic, so its centroid sits at the origin plus the offset across the ray.
    return z * ray - to_ray.T @ np.array([centroid[0], centroid[1], 0.0])


def start_translation(template, rotation: np.ndarray, translation: np.ndarray, evidence: FrameEvidence,
                      previous: np.ndarray | None = None) -> np.ndarray:
    """The object stage's start for a frame: the mask's translation where SIF-Net's visibility
    is at least START_MASK_VISIBILITY or the mask puts the object more than START_DEPTH_GAP
    deeper or nearer than ``translation`` (SIF-Net's: its field covers ±1 m around the body, an
    object farther off lands anywhere); otherwise SIF-Net's. In the second case, with the
    previous frame's start given, the one of the two nearer it: an object partly hidden makes
    the mask's depth as uncertain as SIF-Net's visibility, and it moves a few centimetres a
    frame (a trash bin hidden behind the body lifting it, SIF-Net's visibility 0.36 where 0.03
    was seen, was put 4 m too far by its mask, SIF-Net's within 15 cm). The gap rule was chosen
    on validation sequences over one that allows any visibility from SIF-Net's less 0.3 up to 1
    (it lost on the keyboard lying on a table, object CD w=1 41.9 against 31.1 cm)."""
    translation = np.asarray(translation, float)
    from_mask = mask_translation(template, rotation, evidence)
    if from_mask is None:
        return translation
    if evidence.visibility >= START_MASK_VISIBILITY:
        return from_mask
    if abs(translation[2] / from_mask[2] - 1.0) > START_DEPTH_GAP:
        if previous is None or np.linalg.norm(from_mask - previous) <= np.linalg.norm(translation - previous):
            return from_mask
    return translation


# The heading search of an object no one holds (``HeadingSearch``): upright headings this many
# degrees apart, each fitted to the mask (silhouette, floor, upright) for HEADING_COARSE
# evaluations, the HEADING_KEEP best of them for HEADING_FINE more.
HEADING_STEP_DEG = 15
HEADING_COARSE, HEADING_KEEP, HEADING_FINE = 6, 3, 14
# Silhouette costs within this share of the least do not tell two headings apart: a monitor's
# or a backpack's outline seen from the front fits its back as well (0.77 against 0.79 px on
# val002, where a suitcase's true heading costs 0.94 and the next 1.05). Of such, the one
# nearest HVOP-Net's is taken: it has seen the object's appearance (preferring the heading kept
# from before instead held a backpack's first, wrong, choice: 175° off on val007).
HEADING_TIE = 0.05
# The candidates' silhouettes are rasterised this coarsely for their depth from the mask's area
# (a start: within a few per cent of 200 cells, at a tenth of the time).
HEADING_CELLS = 64
# While its mask's centre stays within HEADING_MOVED_PX of where the kept heading was found, a
# frame takes the kept pose as it is; every HEADING_CHECK frames, or once the mask has moved,
# the kept heading is fitted again against HVOP-Net's stood upright, and every HEADING_REFRESH
# frames against all headings (all of them at every frame cost 0.6 s a frame at one thread).
HEADING_MOVED_PX = 3.0
HEADING_CHECK, HEADING_REFRESH = 8, 48


def stood_upright(rotation: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) turned least so that the template's up axis y lies along ±``normal``."""
    from scipy.spatial.transform import Rotation

    y = np.asarray(rotation)[:, 1]
    target = normal if y @ normal >= 0 else -normal
    return Rotation.align_vectors([target], [y])[0].as_matrix() @ np.asarray(rotation)


def upright_headings(normal: np.ndarray, step_deg: float = HEADING_STEP_DEG) -> np.ndarray:
    """(360/step, 3, 3) rotations standing the template's y along ``normal``, at headings
    ``step_deg`` apart about it."""
    from scipy.spatial.transform import Rotation

    base = Rotation.align_vectors([normal], [[0.0, 1.0, 0.0]])[0]
    angles = np.radians(np.arange(0.0, 360.0, step_deg))
    return np.stack([(Rotation.from_rotvec(np.asarray(normal) * a) * base).as_matrix() for a in angles])


def search_heading(template, evidence: FrameEvidence, candidates: np.ndarray, floor: FloorPlane,
                   cfg: ObjectStageConfig = ObjectStageConfig(), iterations: int = HEADING_COARSE + HEADING_FINE,
                   translations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each candidate rotation (K, 3, 3), at ``translations`` (K, 3) or placed by the mask
    (``mask_translation``), fitted to the mask for ``iterations`` evaluations: the silhouette,
    the floor's support and upright (``cfg``'s weights), nothing else. Returns the fitted
    rotations (K, 3, 3), translations (K, 3) and their silhouette costs (K,) (pixels at 640
    width; inf where the mask gives no place). The candidates are frames of one fit, side by
    side: without temporal terms they do not interact."""
    from dataclasses import replace

    starts = (list(translations) if translations is not None
              else [mask_translation(template, r, evidence, HEADING_CELLS) for r in candidates])
    placed = np.array([s is not None for s in starts])
    rot, transl, cost = np.array(candidates, float), np.zeros((len(candidates), 3)), np.full(len(candidates), np.inf)
    if not placed.any():
        return rot, transl, cost
    fit_cfg = replace(cfg, w_field=0.0, w_accel=0.0, w_rotation=0.0, w_contact=0.0, w_touch=0.0, contact_rounds=1,
                      iterations=iterations, optimiser="lbfgs")
    idx = np.flatnonzero(placed)
    fit = fit_object(template, [evidence] * len(idx), rot[idx], np.stack([starts[i] for i in idx]), cfg=fit_cfg,
                     floor=floor, standing=np.ones(len(idx), bool))
    rot[idx], transl[idx], cost[idx] = fit.rotation, fit.translation, fit.info["silhouette_per_frame"]
    return rot, transl, cost


class HeadingSearch:
    """The start of frames whose object no one holds (SIF-Net puts no body vertex in contact, or
    the object lies out of its reach, ``object_stage.in_reach``), frame by frame as a stream
    gives them. HVOP-Net's rotation carried to an object standing alone may be 90° off its
    heading (a suitcase left standing 3 m from the person: SIF-Net's rotation there comes from
    a field trained near the body). An object no one holds stands on the floor or a table,
    upright as its template is built: of the upright headings (``upright_headings``),
    HVOP-Net's rotation stood upright and the heading kept from before, the one whose
    silhouette, fitted to the mask (``search_heading``), costs least is the start, rotation and
    translation (of those alike, HEADING_TIE, the one nearest HVOP-Net's).
    ``start(...)`` → (rotation, translation, searched); other frames pass through."""

    def __init__(self, template, cfg: ObjectStageConfig = ObjectStageConfig()) -> None:
        self.template, self.cfg = template, cfg
        self.spherical = template.symmetry.kind == "spherical"    # a ball has no heading
        self.kept: tuple[np.ndarray, np.ndarray] | None = None   # the heading found, its pose
        self.kept_at = np.zeros(2)                                # the mask's centre there (pixels)
        self.since_check = self.since_full = 0

    def start(self, evidence: FrameEvidence, rotation: np.ndarray, translation: np.ndarray,
              floor: FloorPlane | None) -> tuple[np.ndarray, np.ndarray, bool]:
        from scipy.spatial.transform import Rotation

        from vistracker_ros.joint_optimisation.object_stage import in_reach

        held = ((evidence.body_udf_o < self.cfg.contact_below).any()
                and in_reach([evidence], np.asarray(translation)[None])[0])
        self.since_check += 1
        self.since_full += 1
        if floor is None or evidence.mask is None or not len(evidence.body_vertices) or held or self.spherical:
            # Held, it may turn: the next frame no one holds fits the kept heading again.
            self.since_check = HEADING_CHECK
            return rotation, translation, False
        moved = np.linalg.norm(evidence.mask.centre - self.kept_at) > HEADING_MOVED_PX
        if self.kept is not None and not moved and self.since_check < HEADING_CHECK:
            return self.kept[0], self.kept[1], True
        upright = stood_upright(rotation, floor.normal)[None]
        if self.kept is None or self.since_full >= HEADING_REFRESH:
            # Coarse over all headings, then the best few further.
            rot, transl, cost = search_heading(self.template, evidence, np.concatenate([upright,
                                               upright_headings(floor.normal)]), floor, self.cfg, HEADING_COARSE)
            best = np.argsort(cost)[:HEADING_KEEP]
            best = best[np.isfinite(cost[best])]
            # With each its half turn about the floor's normal: the outline's own ambiguity.
            half = Rotation.from_rotvec(np.pi * floor.normal).as_matrix()
            candidates, starts = np.concatenate([rot[best], half @ rot[best]]), np.concatenate([transl[best]] * 2)
            if self.kept is not None:
                candidates, starts = np.concatenate([self.kept[0][None], candidates]), np.concatenate([self.kept[1][None], starts])
            self.since_full = 0
        else:
            candidates, starts = np.stack([self.kept[0], upright[0]]), None
        if not len(candidates):
            self.kept = None
            return rotation, translation, False
        iterations = HEADING_FINE if starts is not None else HEADING_COARSE + HEADING_FINE
        rot, transl, cost = search_heading(self.template, evidence, candidates, floor, self.cfg, iterations, starts)
        if not np.isfinite(cost.min()):
            self.kept = None
            return rotation, translation, False
        alike = np.flatnonzero(cost <= (1 + HEADING_TIE) * cost.min())
        best = int(alike[np.argmin(self.template.symmetry.error_deg(upright.repeat(len(alike), 0), rot[alike]))])
        self.kept, self.kept_at, self.since_check = (rot[best], transl[best]), evidence.mask.centre.copy(), 0
        return rot[best], transl[best], True


def object_init(raw: Results, prefit: Results, infill, template=None,
                evidence: list[FrameEvidence] | None = None) -> ObjectInit | None:
    """From SIF-Net's per-frame results (``sifnet.benchmark.predict_sequence``), the prefit's
    bodies of the same frames and an infiller (``hvop.HVOPInfill``, or None for SIF-Net's
    rotations as they are); None when no frame has a pose. The template's symmetry goes to the
    infiller; with the frames' evidence too, each start goes through ``start_translation``."""
    from vistracker_ros.hvop.infill import ObjectTrack
    from vistracker_ros.hvop.sequences import body_rotations
    from vistracker_ros.objects import Symmetry
    from vistracker_ros.sifnet.benchmark import filled_rotations

    rot, vis = filled_rotations(raw)
    if rot is None:
        return None
    has = np.array([f.object_translation is not None for f in raw.frames])
    idx = np.flatnonzero(has)
    transl = np.zeros((len(raw.frames), 3))
    for c in range(3):
        transl[:, c] = np.interp(np.arange(len(raw.frames)), idx, [raw.frames[i].object_translation[c] for i in idx])
    first = int(idx[0])
    if infill is not None:
        # From the first pose on, as the graph's HVOP-Net starts: before it the rotation is only
        # the first one held, at visibility 0, and would shift the infill's clips and smoothing.
        body = prefit.stacked_body()
        symmetry = template.symmetry if template is not None else Symmetry.none()
        rot[first:] = infill(ObjectTrack(body_rotations(body)[first:], body["transl"][first:], rot[first:],
                                         vis[first:], symmetry))
    if template is not None and evidence is not None:
        # From the first pose on, with no frame before it, as ``JointStream`` starts.
        starts = []
        for r, t, e in zip(rot[first:], transl[first:], evidence[first:]):
            starts.append(start_translation(template, r, t, e, starts[-1] if starts else None))
        transl[first:] = np.stack(starts)
    return ObjectInit(np.asarray(rot, float), transl, vis, first)


def empty_evidence(intrinsics) -> FrameEvidence:
    """A frame SIF-Net said nothing about (no body, no masks): only the temporal terms hold it."""
    z3, z = np.zeros((0, 3), np.float32), np.zeros(0, np.float32)
    return FrameEvidence(0.0, z3, z, np.zeros(0, np.int64), z3, z, np.zeros(0, np.int64), None, intrinsics)


def evidence_floor(evidence: list[FrameEvidence], pitch_deg: float | None = None) -> FloorPlane | None:
    """The floor under the SMPL-T bodies of the frames' evidence (their foot vertices,
    ``sifnet.floor.body_floor``; ``pitch_deg`` the camera's where known); None where none is found."""
    feet = [e.body_vertices[foot_vertices(e.body_parts)] for e in evidence if len(e.body_vertices)]
    return body_floor(np.stack(feet), pitch_deg) if feet else None


def _searched_starts(template, evidence: list[FrameEvidence], init: ObjectInit, cfg: ObjectStageConfig,
                     floor: FloorPlane | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch stage's starts: ``init``'s through ``HeadingSearch``, frame by frame as a
    stream's. Rotations (T, 3, 3), translations (T, 3) and the frames searched (T,) bool, held upright."""
    rot, transl, standing = init.rotation.copy(), init.translation.copy(), np.zeros(len(evidence), bool)
    if cfg.heading_search and floor is not None:
        search = HeadingSearch(template, cfg)
        for i, e in enumerate(evidence):
            rot[i], transl[i], standing[i] = search.start(e, rot[i], transl[i], floor)
    return rot, transl, standing


def fit_object_windows(template, evidence: list[FrameEvidence], init: ObjectInit,
                       cfg: ObjectStageConfig = ObjectStageConfig(), window: int = BATCH_WINDOW,
                       progress=None, pitch_deg: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch object stage: consecutive windows of ``window`` frames, each continuing the
    acceleration from the two frames before it and starting k from the window before, all on
    the floor under the whole sequence's bodies (``evidence_floor``, with ``pitch_deg``).
    Returns rotations (T, 3, 3), translations (T, 3) and each frame's scale k (T,)."""
    n = len(evidence)
    floor = evidence_floor(evidence, pitch_deg) if cfg.uses_floor else None
    start_rot, start_transl, standing = _searched_starts(template, evidence, init, cfg, floor)
    rot, transl, scale = start_rot.copy(), start_transl.copy(), np.ones(n)
    k = 1.0
    for start in range(0, n, window):
        end = min(n, start + window)
        context = (rot[max(0, start - 2):start], transl[max(0, start - 2):start]) if start else None
        fit = fit_object(template, evidence[start:end], start_rot[start:end], start_transl[start:end],
                         cfg=cfg, context=context, scale=k, floor=floor, standing=standing[start:end])
        rot[start:end], transl[start:end], scale[start:end] = fit.rotation, fit.translation, fit.scale
        k = fit.scale
        if progress:
            progress(f"object stage: frames {start}–{end - 1}, k {fit.scale:.3f}, {fit.info['seconds']:.1f} s")
    return rot, transl, scale


class ObjectStageStream:
    """The object stage on a stream: ``push(evidence, rotation, translation)`` per frame (its
    SIF-Net evidence and HVOP-Net's pose) → the frames published by it, as (index, rotation
    (3, 3), translation (3,), k); ``flush()`` publishes the rest. A published frame is final:
    the next updates see the two last ones as fixed context for the acceleration. The floor is
    the one under the bodies pushed so far (``FloorTracker``, with ``pitch_deg`` where known)."""

    def __init__(self, template, cfg: ObjectStageConfig = ObjectStageConfig(), window: int = ONLINE_WINDOW,
                 stride: int = ONLINE_STRIDE, iterations: int = ONLINE_ITERATIONS,
                 max_update_seconds: float | None = None, pitch_deg: float | None = None) -> None:
        from dataclasses import replace

        if not 0 < stride <= window:
            raise ValueError(f"object stage stride {stride} must lie in (0, window {window}]")
        self.template, self.window, self.stride, self.seconds = template, window, stride, max_update_seconds
        self.cfg = replace(cfg, iterations=iterations)
        prepare_template(template, self.cfg)
        self.evidence: list[FrameEvidence] = []
        self.start_rot: list[np.ndarray] = []      # HVOP-Net's, the start and the deviation term's
        self.start_transl: list[np.ndarray] = []
        self.rot: list[np.ndarray] = []            # the latest solution of each unpublished frame
        self.transl: list[np.ndarray] = []
        self.published: list[tuple[np.ndarray, np.ndarray]] = []   # the last two, for the acceleration
        self.first = 0                             # stream index of the first unpublished frame
        self.scale = 1.0
        self.fresh = 0
        self.pitch_deg = pitch_deg
        self.floor: FloorTracker | None = None     # made at the first body (its foot vertices)
        self.heading = HeadingSearch(template, self.cfg) if cfg.heading_search and cfg.uses_floor else None
        self.standing: list[bool] = []             # the start's heading searched (HeadingSearch), held upright
        self.unsearched = 0                        # the newest frames, not yet through HeadingSearch (no floor yet)

    def push(self, evidence: FrameEvidence, rotation: np.ndarray, translation: np.ndarray) -> list:
        self.evidence.append(evidence)
        if self.cfg.uses_floor and len(evidence.body_vertices):
            if self.floor is None:
                self.floor = FloorTracker(foot_vertices(evidence.body_parts), self.pitch_deg)
            self.floor.add(evidence.body_vertices)
        for out, x in ((self.start_rot, rotation), (self.rot, rotation), (self.start_transl, translation),
                       (self.transl, translation)):
            out.append(np.asarray(x, float))
        self.standing.append(False)
        self.unsearched += 1
        self.fresh += 1
        if self.fresh < self.stride:
            return []
        self._update()
        return self._publish(max(0, len(self.evidence) - (self.window - self.stride)))

    def flush(self) -> list:
        if self.fresh:
            self._update()
        return self._publish(len(self.evidence))

    def _update(self) -> None:
        t0 = time.perf_counter()
        plane = None if self.floor is None else self.floor.plane
        if self.heading is not None and plane is not None:
            # In order: the search keeps a heading from frame to frame.
            for i in range(max(0, len(self.evidence) - self.unsearched), len(self.evidence)):
                r, t, self.standing[i] = self.heading.start(self.evidence[i], self.start_rot[i],
                                                            self.start_transl[i], plane)
                if self.standing[i]:
                    self.start_rot[i], self.rot[i], self.start_transl[i], self.transl[i] = r, r, t, t
            self.unsearched = 0
        context = None
        if self.published:
            context = (np.stack([r for r, _ in self.published]), np.stack([t for _, t in self.published]))
        fit = fit_object(self.template, self.evidence, np.stack(self.rot), np.stack(self.transl),
                         hvop_rotation=np.stack(self.start_rot), cfg=self.cfg, context=context, scale=self.scale,
                         # the heading search's time counts against the update's bound
                         seconds=None if self.seconds is None else max(0.0, self.seconds - (time.perf_counter() - t0)),
                         floor=plane,
                         standing=np.array(self.standing))
        self.rot, self.transl = list(fit.rotation), list(fit.translation)
        self.scale, self.fresh = fit.scale, 0

    def _publish(self, count: int) -> list:
        out = []
        for _ in range(count):
            r, t = self.rot.pop(0), self.transl.pop(0)
            for queue in (self.evidence, self.start_rot, self.start_transl, self.standing):
                queue.pop(0)
            out.append((self.first, r, t, self.scale))
            self.published = (self.published + [(r, t)])[-2:]
            self.first += 1
        return out


@dataclass
class JointInput:
    """One frame's inputs to the joint optimisation on a stream: body, the prefit's SMPL-T body
    (BodyParams arrays of one frame); evidence, SIF-Net's points and the masks; rotation (3, 3)
    and translation (3,), HVOP-Net's object pose (template → camera), or None before the object
    was first seen."""

    body: dict[str, np.ndarray]
    evidence: FrameEvidence
    rotation: np.ndarray | None
    translation: np.ndarray | None


@dataclass
class JointOutput:
    """One frame's final body, object pose (None: no object tracked yet) and visibility."""

    body: dict[str, np.ndarray]
    rotation: np.ndarray | None
    translation: np.ndarray | None
    visibility: float


class JointStream:
    """The joint optimisation as an online stage (``runtime.OnlineStage``): ``push(stamp,
    JointInput)`` → the (stamp, JointOutput) pairs that are final, in stamp order.

    The object stage runs on ``ObjectStageStream``'s sliding windows, from HVOP-Net's poses; a
    frame without one (no object seen yet) goes out at once with its body, after the frames
    held. ``template`` None: no object stage, HVOP-Net's poses pass through. The body is the
    prefit's, rescaled by the window's k where the object stage fits the SMPL-T world's scale
    (``model`` given); the body stage (Eq. 3) is not in yet."""

    def __init__(self, template, cfg: ObjectStageConfig = ObjectStageConfig(), model: BodyModel | None = None,
                 **stream) -> None:
        self.template, self.cfg, self.model, self.stream_args = template, cfg, model, stream
        self.objects = self._new_stream()
        self.held: list[tuple[int, dict, float]] = []   # (stamp, body, visibility) of the frames in ``objects``
        self.last_start: np.ndarray | None = None         # the object stage's start of the frame before

    def _new_stream(self) -> ObjectStageStream | None:
        return None if self.template is None else ObjectStageStream(self.template, self.cfg, **self.stream_args)

    @property
    def pending(self) -> int:
        return len(self.held)

    def push(self, stamp_ns: int, inputs: JointInput) -> list[tuple[int, JointOutput]]:
        x, vis = inputs, float(inputs.evidence.visibility)
        if self.objects is None or x.rotation is None:
            return self.flush() + [(stamp_ns, JointOutput(x.body, x.rotation, x.translation, vis))]
        self.held.append((stamp_ns, x.body, vis))
        start = self.last_start = start_translation(self.template, x.rotation, x.translation, x.evidence,
                                                    self.last_start)
        return self._out(self.objects.push(x.evidence, x.rotation, start))

    def flush(self) -> list[tuple[int, JointOutput]]:
        if self.objects is None or not self.held:
            return []
        out = self._out(self.objects.flush())
        self.objects, self.last_start = self._new_stream(), None
        return out

    def _out(self, published: list) -> list[tuple[int, JointOutput]]:
        out = []
        for _, rot, transl, k in published:  # in order, one per held frame
            stamp, body, vis = self.held.pop(0)
            if self.model is not None and abs(k - 1.0) > 1e-4:
                body = {key: v[0] for key, v in scale_body(self.model, {key: np.asarray(v)[None] for key, v in
                                                                        body.items()}, k).items()}
            out.append((stamp, JointOutput(body, rot, transl, vis)))
        return out


def fit_object_online(template, evidence: list[FrameEvidence], init: ObjectInit,
                      cfg: ObjectStageConfig = ObjectStageConfig(), **stream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ObjectStageStream`` over a recorded sequence, frame by frame as a live camera gives them:
    rotations (T, 3, 3), translations (T, 3), k (T,) as published."""
    s = ObjectStageStream(template, cfg, **stream)
    n = len(evidence)
    rot, transl, scale = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.ones(n)
    out = []
    for e, r, t in zip(evidence, init.rotation, init.translation):
        out += s.push(e, r, t)
    for i, r, t, k in out + s.flush():
        rot[i], transl[i], scale[i] = r, t, k
    return rot, transl, scale


def joint_results(prefit: Results, raw: Results, rotation: np.ndarray | None, translation: np.ndarray | None,
                  scale: np.ndarray | None, model: BodyModel | None, first: int = 0) -> Results:
    """The final results: the prefit's bodies scaled by their window's k (``model`` None: as
    they are), the object poses, SIF-Net's visibility; frames the prefit had not tracked stay
    not valid. rotation (N, 3, 3), translation (N, 3) and k (N,) are those of the frames from
    ``first`` on (N = T − first); the frames before have no object pose and k 1, as all frames
    have where rotation is None (no object tracked)."""
    out = Results(body_model=prefit.body_model, object_category=raw.object_category,
                  object_template=raw.object_template, fps=raw.fps)
    n = len(raw.frames)
    if rotation is None:
        first = n
    bodies = prefit.stacked_body()
    k_all = np.ones(n)
    if scale is not None:
        k_all[first:] = scale
    if model is not None:
        for k in np.unique(k_all):
            sel = np.flatnonzero(k_all == k)
            scaled = scale_body(model, {key: v[sel] for key, v in bodies.items()}, float(k))
            for key in bodies:
                bodies[key][sel] = scaled[key]
    for i, (f, r) in enumerate(zip(prefit.frames, raw.frames)):
        tracked = i >= first
        out.frames.append(FrameResult(name=f.name, stamp_ns=f.stamp_ns, valid=f.valid,
                                      body={key: bodies[key][i] for key in bodies},
                                      object_rotation=rotation[i - first] if tracked else None,
                                      object_translation=translation[i - first] if tracked else None,
                                      object_visibility=r.object_visibility))
    return out
