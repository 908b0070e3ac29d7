"""The joint optimisation's object stage (paper Eq. 4 and 5), the body held fixed.

Per frame i of a window, the template's rotation R_i (on SO(3): R⁰_i·exp(ω_i)) and
translation t_i, and one scale k of the SMPL-T world for the window, minimise

    Σ_i v_i [λ_o F_i + λ_occ S_i]         SIF-Net's field and the occlusion-aware silhouette
    + λ_ao Σ_i ‖O_i − 2O_{i+1} + O_{i+2}‖² the template's acceleration
    + λ_R Σ_i ‖(R_i − R^hvop_i)·M‖²        the deviation from HVOP-Net's rotation
    + λ_c Σ_i C_i + λ_t Σ_i H_i            contacts (Eq. 5), and the hands' touch (beyond the paper)
    + λ_f Σ_i G_i + λ_u Σ_i U_i            the floor's support, upright (beyond the paper)

with v_i SIF-Net's visibility and
  - F_i: SIF-Net's points on the object surface against the posed template, both ways, each
    distance clamped at δ_o: the points' distances to the template's surface (a signed
    distance grid in the template's frame, sampled trilinearly), and, with a quarter of the
    weight, 100 template surface samples to the nearest point (so that the points cover the
    template rather than one face of it; with the 300 of O_i the search for the nearest cost a
    quarter of the stage's time, for the same fit). The authors query the network at the
    template's vertices at every step; the points SIF-Net's surface search already found are
    its zero level set, and these distances cost a thousandth of a network pass here.
  - S_i: projected surface samples outside both the object and the person masks, by their
    distance to their edge (the positive part of a signed distance transform; the person may
    hide the object: those pixels do not count against it),
    and object-mask pixels not covered by the projection, by their distance to the nearest
    projected sample; pixels at 640 width. A distance transform sampled at projected points
    instead of a rendered silhouette: no differentiable rasteriser on this CPU.
  - C_i: the Chamfer distance (squared), part by part, between the template samples at
    SIF-Net's points predicted in contact (human distance under ε; each point's nearest
    sample at the start) and the body vertices predicted in contact (object distance under ε);
    a tenth of it (``contact_resting``) in frames resting on the floor (below): the floor and
    the silhouette place a box pushed along it, and the crouching pusher's body is the less sure.
  - H_i: in frames held, the body vertices SIF-Net predicts in contact (object distance under
    ε) at that predicted distance from the posed template: the mean of (d_i(v) − u_v)², d the
    signed distance to the template's surface. C_i needs SIF-Net's object points in contact
    too, and in a lift it finds few (0–16, against 200 body vertices): there the hands place
    the object, SIF-Net's object points lying 20–30 cm off. Held: off the floor, and the
    median |d_i(v) − u_v| under ``touch_gate`` at the round's start: a monitor on a table is
    off the floor while the person walks up, and SIF-Net puts the forearms 2 m away in contact.
  - k: SIF-Net's points and the body live in the SMPL-T world, whose scale is the prefit's
    monocular guess (a child fitted as an adult farther away); the template's size and the
    silhouette fix the object's absolute depth, so k·(points, body) lets the two agree, and
    the body is then k times larger and farther (``scale``). k = 1 without ``fit_scale``.

  - G_i: with the floor under the SMPL-T bodies known (``sifnet.floor``), h_i the height of the
    posed template's lowest point (of its convex hull's vertices) above it: h_i² in frames
    where the object rests on the floor (h_i under ``rest_below`` at the round's start: no one holds a box that low), and
    max(0, −h_i)² in all (nothing sinks into the floor). An object standing free beside the
    person is placed along its pixels' rays by the silhouette's size alone, 20–40 cm off; the
    floor meets that ray at one depth. And in resting frames λ_u (1 − (n·R_i·y)²): the object
    stands as its template does (templates are built y up, ``objects.templates``), since a
    tilt lowers a box's corner and sets it too near; so too in the frames whose start's heading
    was searched (``standing``: no one holds the object, ``run.HeadingSearch``).

F_i and C_i count only in frames whose start lies within SIF-Net's box (±1 m around the body
centre, allowing for the body's monocular scale: ``in_reach``): its field is trained and
searched there, and of an object lying farther off (the mask's start,
``run.start_translation``) its points say nothing.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import roma
import torch
import torch.nn.functional as F
import trimesh
from scipy.spatial import cKDTree

from vistracker_ros.fitting import Term, energy, optimise
from vistracker_ros.geometry import project
from vistracker_ros.geometry.nearest import nearest_distance
from vistracker_ros.joint_optimisation.evidence import FrameEvidence
from vistracker_ros.objects import ObjectTemplate
from vistracker_ros.sifnet.dataset import nearest_members
from vistracker_ros.sifnet.floor import FloorPlane
from vistracker_ros.sifnet.inputs import HALF_EXTENT

__all__ = ["ObjectFit", "ObjectStageConfig", "contact_sets", "fit_object", "in_reach", "prepare_template",
           "template_samples"]



@dataclass
class ObjectStageConfig:
    """Weights (the paper's are for SMPL and its networks; these are chosen on the validation
    split, with the sweep in docs/joint_optimisation.md) and the stage's settings."""

    samples: int = 300               # template surface samples (field, acceleration, contacts)
    cover_samples: int = 100         # others, for the field's cover direction (a nearest-point search at each evaluation)
    silhouette_samples: int = 800    # projected for the silhouette (fewer leave gaps between them in the mask)
    w_field: float = 30.0            # λ_o, on the mean clamped distance, metres
    field_clamp: float = 0.1         # δ_o, metres
    w_silhouette: float = 100.0      # λ_occ, on mean distances in pixels at 640 width
    w_accel: float = 1.0e4           # λ_ao, on the samples' mean squared acceleration, m² per frame²
    w_rotation: float = 200.0        # on ‖(R − R_hvop)·M‖²_F
    w_contact: float = 1.0e3         # λ_c, on the Chamfer distance (mean squared both ways), m²
    contact_resting: float = 0.1     # λ_c's share in frames resting on the floor (the floor holds them there)
    contact_below: float = 0.08      # ε, metres
    contact_rounds: int = 2          # the contact sets are found anew this many times (iterations split among them)
    w_touch: float = 3.0e3           # λ_t, on the mean squared gap between a contact vertex's distance to the template and SIF-Net's, m²
    touch_gate: float = 0.3          # metres: H_i only where the median gap is under this at the round's start (the hands are on it)
    w_floor: float = 1.0e4           # λ_f, on the lowest point's squared height above the floor, m²
    rest_below: float = 0.15         # metres: a lowest point under this at a round's start rests on the floor
    w_upright: float = 1.0e4         # on 1 − (n·R·y)² in resting frames: the template's up axis y along the floor's n
    heading_search: bool = True      # where no one holds the object, the start's heading searched by the silhouette (run.HeadingSearch)
    fit_scale: bool = False          # one scale k of the SMPL-T world per window (off: see the docs)
    iterations: int = 100            # loss evaluations (L-BFGS)
    optimiser: str = "lbfgs"
    lr: float = 0.01                 # Adam's, when chosen

    @property
    def uses_floor(self) -> bool:
        """Whether a floor term is on (both read the frames resting on the floor)."""
        return self.w_floor > 0 or self.w_upright > 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ObjectFit:
    """rotation (T, 3, 3), translation (T, 3): template → camera; scale: k of the SMPL-T world;
    info: the final value of each term and the time taken, and each frame's silhouette cost S_i
    (``silhouette_per_frame`` (T,), pixels at 640 width; 0 without a mask)."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    info: dict


# What the stage derives from a template, once per template (an online stream fits every few frames).
_PER_TEMPLATE: dict = {}


def _per_template(template: ObjectTemplate, what: tuple, make):
    key = (template.source, template.vertices.tobytes(), what)
    if key not in _PER_TEMPLATE:
        _PER_TEMPLATE[key] = make()
    return _PER_TEMPLATE[key]


def template_samples(template: ObjectTemplate, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) area samples of the template's surface, template frame (trimesh, seeded)."""
    def make():
        points, _ = trimesh.sample.sample_surface(template.mesh(), n, seed=seed)
        return np.asarray(points, np.float32)
    return _per_template(template, ("samples", n, seed), make)


# The reverse direction (template samples → SIF-Net's points) sees the points' spacing as
# error, so it only keeps the template covered; the points → surface distance places it.
COVER_SHARE = 0.25


def _distance_grid(template: ObjectTemplate, resolution: int = 64, margin: float = 0.12):
    """The template's signed distance on a resolution³ grid over its box ± margin (metres):
    (1, 1, R, R, R) in grid_sample's (z, y, x) order, and the box's corners lo, hi (3,).
    Computed once per template (0.3 s)."""
    from vistracker_ros.objects.surface import SurfaceDistance

    def make():
        lo = template.vertices.min(0) - margin
        hi = template.vertices.max(0) + margin
        axes = [np.linspace(a, b, resolution) for a, b in zip(lo, hi)]
        zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        points = np.stack([xx, yy, zz], -1).reshape(-1, 3)
        signed = SurfaceDistance(template).closest(points)[0].reshape(resolution, resolution, resolution)
        return (torch.from_numpy(signed.astype(np.float32))[None, None], torch.as_tensor(lo, dtype=torch.float32),
                torch.as_tensor(hi, dtype=torch.float32))
    return _per_template(template, ("grid", resolution, margin), make)


def _template_distance(grid, local: torch.Tensor, signed: bool = False) -> torch.Tensor:
    """(T, M, 3) points in the template's frame → (T, M) distances to its surface, unsigned or
    ``signed`` (negative inside); beyond the grid, at least the distance to the grid's box."""
    sdf, lo, hi = grid
    inside = torch.minimum(torch.maximum(local, lo), hi)
    norm = 2 * (inside - lo) / (hi - lo) - 1
    d = F.grid_sample(sdf.expand(len(local), -1, -1, -1, -1), norm[:, :, None, None], align_corners=True)
    d = d[:, 0, :, 0, 0]
    return (d if signed else d.abs()) + (local - inside).norm(dim=-1)


def contact_sets(samples: cKDTree, rotation: np.ndarray, translation: np.ndarray, ev: FrameEvidence,
                 below: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's contact sets (Eq. 5): the template samples (a KD-tree over them, template
    frame; indices (P,), parts (P,)) at the SIF-Net points predicted within ``below`` of the body
    (each point's nearest sample at the given pose), and the body vertices (B, 3), parts (B,)
    predicted within ``below`` of the object, of the parts the object side has."""
    near_body = ev.object_udf_h < below
    if not near_body.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.float32), np.zeros(0, np.int64)
    local = (ev.object_points[near_body] - translation) @ rotation
    _, idx = samples.query(local)
    pairs = np.unique(np.stack([idx, ev.object_parts[near_body]], 1), axis=0)
    body = np.flatnonzero((ev.body_udf_o < below) & np.isin(ev.body_parts, pairs[:, 1]))
    return pairs[:, 0], pairs[:, 1], ev.body_vertices[body], ev.body_parts[body]


# The prefit's body may lie this many times too far or too near along its rays (its log-depth
# error has sd 0.11 over the test split, docs/sifnet.md: three of them), and SIF-Net's box with it.
REACH_SCALE = 1.4


def in_reach(evidence: list[FrameEvidence], translation: np.ndarray) -> np.ndarray:
    """(T,) bool: frames whose object centre ``translation`` (T, 3) m lies within SIF-Net's box
    (±HALF_EXTENT on each axis) around the mean c of the SMPL-T vertices, for some scale k of
    the body in [1/REACH_SCALE, REACH_SCALE] (k·c: the body slid along its ray, monocular
    scale): a held object placed at its true depth by the mask is in reach of a body fitted 30 %
    too far. A frame without a body counts as in reach (it has no SIF-Net points either)."""
    out = np.ones(len(evidence), bool)
    ks = np.geomspace(1 / REACH_SCALE, REACH_SCALE, 41)
    for i, (e, t) in enumerate(zip(evidence, np.asarray(translation))):
        if len(e.body_vertices):
            c = e.body_vertices.mean(0)
            out[i] = (np.abs(t - ks[:, None] * c).max(1) <= HALF_EXTENT).any()
    return out


FAR = 1.0e4   # metres or pixels: where padding points lie, so that no nearest-neighbour search picks them


def _padded(arrays: list[np.ndarray], dim: int, fill: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Variable-length (n_i, dim) arrays → (T, n_max, dim) padded with ``fill`` and its (T, n_max) validity."""
    n = max([len(a) for a in arrays] + [1])
    out = np.full((len(arrays), n, dim), fill, np.float32)
    valid = np.zeros((len(arrays), n), bool)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
        valid[i, :len(a)] = True
    return torch.from_numpy(out), torch.from_numpy(valid)


def hull_points(template: ObjectTemplate) -> np.ndarray:
    """(H, 3) float32 the vertices of the template's convex hull, template frame: at any pose its
    lowest point is one of them. Surface samples miss it: the lowest of 300 lay 3.5 cm above a
    suitcase's wheels, which the floor term then sank into the floor, and along a ray that
    meets the floor at a shallow angle that put the suitcase 14 cm too far."""
    return _per_template(template, ("hull",), lambda: np.asarray(template.mesh().convex_hull.vertices, np.float32))


def _sample_sets(template: ObjectTemplate, cfg: ObjectStageConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The template's surface samples fit_object uses, each set seeded apart: O_i (field,
    acceleration, contacts), the silhouette's and the field's cover direction's."""
    return (template_samples(template, cfg.samples), template_samples(template, cfg.silhouette_samples, seed=1),
            template_samples(template, cfg.cover_samples, seed=2))


def prepare_template(template: ObjectTemplate, cfg: ObjectStageConfig) -> None:
    """What ``fit_object`` derives from the template (its distance grid and surface samples),
    made now: a stream's first update would otherwise stall on it (seconds on a busy machine)."""
    _distance_grid(template)
    _sample_sets(template, cfg)
    hull_points(template)


def fit_object(template: ObjectTemplate, evidence: list[FrameEvidence], rotation: np.ndarray, translation: np.ndarray,
               hvop_rotation: np.ndarray | None = None, cfg: ObjectStageConfig = ObjectStageConfig(),
               context: tuple[np.ndarray, np.ndarray] | None = None, scale: float = 1.0,
               seconds: float | None = None, floor: FloorPlane | None = None,
               standing: np.ndarray | None = None) -> ObjectFit:
    """The object stage over T frames.

    rotation (T, 3, 3), translation (T, 3): the start (HVOP-Net's rotation, SIF-Net's
    translation); hvop_rotation (T, 3, 3): the rotations the deviation term keeps to (default
    the start); context: the rotations (C, 3, 3) and translations (C, 3) of frames just before,
    already fixed, that the acceleration continues from; scale: the start of k (a previous
    window's); seconds: a time bound besides ``cfg.iterations``; floor: the floor under the
    SMPL-T bodies (camera frame, their world: scaled by k with them), None for no support term;
    standing (T,) bool: frames held upright (λ_u) whatever their height, besides the resting ones.
    """
    t0 = time.perf_counter()
    n_frames = len(evidence)
    if not (len(rotation) == len(translation) == n_frames):
        raise ValueError(f"{n_frames} frames of evidence, {len(rotation)} rotations, {len(translation)} translations")
    samples_np, dense_np, cover_np = _sample_sets(template, cfg)
    samples, dense, cover_samples = (torch.from_numpy(a) for a in (samples_np, dense_np, cover_np))
    r0 = torch.as_tensor(np.asarray(rotation), dtype=torch.float32)
    t_init = torch.as_tensor(np.asarray(translation), dtype=torch.float32)
    r_hvop = r0 if hvop_rotation is None else torch.as_tensor(np.asarray(hvop_rotation), dtype=torch.float32)
    sym_m = torch.from_numpy(template.symmetry.equivalents()[1])
    # The member of HVOP-Net's rotation class nearest the start, once (a symmetric object's
    # rotation is a class; the term must not pull towards another member of it).
    r_ref = nearest_members(r_hvop, r0, template.symmetry)

    grid = _distance_grid(template)
    vis = torch.tensor([e.visibility for e in evidence], dtype=torch.float32)
    sif, sif_valid = _padded([e.object_points for e in evidence], 3, FAR)
    reach = torch.from_numpy(in_reach(evidence, translation))
    has_points = sif_valid.any(1) & reach
    k = evidence[0].intrinsics
    px640 = 640.0 / k.width
    masks = [e.mask for e in evidence]
    with_mask = torch.tensor([m is not None for m in masks])
    if with_mask.any():
        shape = next(m.outside.shape for m in masks if m is not None)
        mscale = next(m.scale for m in masks if m is not None)
        outside = torch.from_numpy(np.stack([m.outside if m is not None else np.zeros(shape, np.float32) for m in masks]))
        cover, cover_valid = _padded([m.coverage if m is not None else np.zeros((0, 2), np.float32) for m in masks], 2)
    c: dict[str, torch.Tensor] = {}
    sample_tree = cKDTree(samples_np)
    use_floor = floor is not None and cfg.uses_floor
    if use_floor:
        up, floor_offset = torch.as_tensor(floor.normal, dtype=torch.float32), float(floor.offset)
        hull = torch.from_numpy(hull_points(template))
    standing = torch.zeros(n_frames, dtype=torch.bool) if standing is None else torch.as_tensor(np.asarray(standing, bool))

    def lowest(r: torch.Tensor, t: torch.Tensor, kk) -> torch.Tensor:
        """(T, 3, 3), (T, 3) a pose → (T,) its lowest hull point's height above the floor, metres."""
        return ((hull[None] @ r.transpose(1, 2) + t[:, None]) @ up).amin(1) - kk * floor_offset

    def associate(rot_now: np.ndarray, transl_now: np.ndarray, k_now: float) -> None:
        """The contact sets at a pose (the template side moves with it), and the frames whose
        object rests on the floor."""
        r_now, t_now = (torch.as_tensor(np.asarray(x), dtype=torch.float32) for x in (rot_now, transl_now))
        if use_floor:
            c["rest"] = lowest(r_now, t_now, k_now) < cfg.rest_below
            c["contact_share"] = torch.where(c["rest"], cfg.contact_resting, 1.0)
        else:
            c["contact_share"] = torch.ones(n_frames)
        sets = [contact_sets(sample_tree, r, t, e, cfg.contact_below) for r, t, e in
                zip(np.asarray(rot_now, np.float32), np.asarray(transl_now, np.float32), evidence)]
        idx, c["obj_valid"] = _padded([s[0][:, None] for s in sets], 1)
        c["obj_idx"] = idx[..., 0].long()
        c["obj_part"] = _padded([s[1][:, None] for s in sets], 1)[0][..., 0]
        c["body"], c["body_valid"] = _padded([s[2] for s in sets], 3)
        c["body_part"] = _padded([s[3][:, None] for s in sets], 1)[0][..., 0]
        c["any"] = c["obj_valid"].any(1) & c["body_valid"].any(1) & reach
        if cfg.w_touch > 0:
            gap = touch_gap(r_now, t_now, k_now).abs().masked_fill(~touch_valid, float("nan")).nanmedian(1).values
            c["held"] = touch_any & (gap < cfg.touch_gate)
            if use_floor:   # resting: the floor places it
                c["held"] &= ~c["rest"]

    if cfg.w_touch > 0:   # the touch term's vertices and their predicted distances do not move with the pose
        touching = [e.body_udf_o < cfg.contact_below for e in evidence]
        touch_vertices, touch_valid = _padded([e.body_vertices[m] for e, m in zip(evidence, touching)], 3)
        touch_udf = _padded([e.body_udf_o[m][:, None] for e, m in zip(evidence, touching)], 1)[0][..., 0]
        touch_any = touch_valid.any(1) & reach

    def touch_gap(r: torch.Tensor, t: torch.Tensor, kk) -> torch.Tensor:
        """(T, V) each touch vertex's signed distance to the posed template less SIF-Net's, metres."""
        return _template_distance(grid, (kk * touch_vertices - t[:, None]) @ r, signed=True) - touch_udf

    associate(np.asarray(rotation), np.asarray(translation), scale)
    before = None
    if context is not None and len(context[0]):
        rc, tc = (torch.as_tensor(np.asarray(x), dtype=torch.float32) for x in context)
        before = (samples[None] @ rc.transpose(1, 2) + tc[:, None])[-2:]

    v = {"omega": torch.zeros(n_frames, 3, requires_grad=True), "delta": torch.zeros(n_frames, 3, requires_grad=True),
         "log_k": torch.tensor([float(np.log(scale))], requires_grad=cfg.fit_scale)}

    def pose():
        r = r0 @ roma.rotvec_to_rotmat(v["omega"])
        t = t_init + v["delta"]
        return r, t, samples[None] @ r.transpose(1, 2) + t[:, None]              # (T, N, 3)

    def field(r, t, posed, kk):
        points = kk * sif
        local = (points - t[:, None]) @ r                                          # into the template frame
        to_template = _template_distance(grid, local).clamp(max=cfg.field_clamp)   # padding: clamped, masked below
        to_template = (to_template * sif_valid).sum(1) / sif_valid.sum(1).clamp(min=1)
        cover = cover_samples[None] @ r.transpose(1, 2) + t[:, None]
        to_points = nearest_distance(cover, points).clamp(max=cfg.field_clamp).mean(1)
        per_frame = torch.where(has_points, to_template + COVER_SHARE * to_points, torch.zeros_like(vis))
        return (vis * per_frame).sum()

    def silhouette_per_frame(r, t):
        uv = project(dense[None] @ r.transpose(1, 2) + t[:, None], k)              # (T, N, 2) pixels
        h, w = outside.shape[-2:]
        at = torch.stack([2 * uv[..., 0] * mscale / w - 1, 2 * uv[..., 1] * mscale / h - 1], -1)[:, :, None]
        out = F.grid_sample(outside[:, None], at, padding_mode="border", align_corners=False)[:, 0, :, 0]
        spill = F.relu(out).mean(1)
        gap = nearest_distance(cover, uv)
        gap = (gap * cover_valid).sum(1) / cover_valid.sum(1).clamp(min=1)
        return torch.where(with_mask, (spill + gap) * px640, torch.zeros_like(vis))

    def silhouette(r, t, posed, kk):
        return (vis * silhouette_per_frame(r, t)).sum() if with_mask.any() else None

    def acceleration(r, t, posed, kk):
        o = posed if before is None else torch.cat([before, posed])
        if len(o) < 3:
            return None
        a = o[:-2] - 2 * o[1:-1] + o[2:]
        return (a ** 2).sum(-1).mean(-1).sum()

    def deviation(r, t, posed, kk):
        return ((r - r_ref) @ sym_m).pow(2).sum((-1, -2)).sum()

    def contact(r, t, posed, kk):
        # Chamfer between the two sets, each point to the nearest of its own body part.
        if not c["any"].any():
            return None
        obj = torch.gather(posed, 1, c["obj_idx"][..., None].expand(-1, -1, 3))
        body = kk * c["body"]
        to_body = nearest_distance(obj, body, c["body_valid"], (c["obj_part"], c["body_part"])) ** 2
        to_obj = nearest_distance(body, obj, c["obj_valid"], (c["body_part"], c["obj_part"])) ** 2
        to_body = (to_body * c["obj_valid"]).sum(1) / c["obj_valid"].sum(1).clamp(min=1)
        to_obj = (to_obj * c["body_valid"]).sum(1) / c["body_valid"].sum(1).clamp(min=1)
        per_frame = torch.where(c["any"], to_body + to_obj, torch.zeros_like(vis))
        return (per_frame * c["contact_share"]).sum()

    def touch(r, t, posed, kk):
        # The body vertices SIF-Net puts in contact at the distance it predicts from the template,
        # whether or not it found object points in contact (few in a lift: 0-16 of 200 vertices),
        # in frames held (associate): a resting object's predicted contacts are often the feet, 30 cm off.
        # Signed: a hand 1 cm inside the object does not pass for one 1 cm outside it.
        if cfg.w_touch <= 0 or not c["held"].any():
            return None
        per_frame = (touch_gap(r, t, kk) ** 2 * touch_valid).sum(1) / touch_valid.sum(1).clamp(min=1)
        return torch.where(c["held"], per_frame, torch.zeros_like(vis)).sum()

    def support(r, t, posed, kk):
        if not use_floor or cfg.w_floor <= 0:
            return None
        h = lowest(r, t, kk)
        return torch.where(c["rest"], h ** 2, F.relu(-h) ** 2).sum()

    def upright(r, t, posed, kk):
        if not use_floor or cfg.w_upright <= 0:
            return None
        tilt = 1 - (r[:, :, 1] @ up) ** 2                                           # (T,) sin² of the up axis' tilt
        return (tilt * (c["rest"] | standing)).sum()

    terms = [Term("field", cfg.w_field, field), Term("silhouette", cfg.w_silhouette, silhouette),
             Term("acceleration", cfg.w_accel, acceleration), Term("rotation", cfg.w_rotation, deviation),
             Term("contact", cfg.w_contact, contact), Term("touch", cfg.w_touch, touch), Term("floor", cfg.w_floor, support),
             Term("upright", cfg.w_upright, upright)]

    def loss():
        r, t, posed = pose()
        return energy(terms, r, t, posed, torch.exp(v["log_k"]))

    # In rounds: the contact sets are found again at each round's pose (the start may be centimetres off).
    rounds = max(1, cfg.contact_rounds if cfg.w_contact > 0 or use_floor else 1)
    for n in range(rounds):
        if n:
            with torch.no_grad():
                r, t, _ = pose()
            associate(r.numpy(), t.numpy(), float(torch.exp(v["log_k"])))
        left = None if seconds is None else max(0.0, seconds - (time.perf_counter() - t0))
        final = optimise(v, loss, max(1, cfg.iterations // rounds), cfg.lr, cfg.optimiser, left)
    with torch.no_grad():
        r, t, posed = pose()
        kk = torch.exp(v["log_k"])
        values = {term.name: (None if (x := term.value(r, t, posed, kk)) is None else float(x)) for term in terms}
        per_frame = silhouette_per_frame(r, t).numpy() if with_mask.any() else np.zeros(n_frames)
    r = roma.special_procrustes(r.detach().double()).numpy()
    info = {"loss": final, "terms": values, "seconds": time.perf_counter() - t0,
            "contact_frames": int(c["any"].sum()), "rest_frames": int(c["rest"].sum()) if use_floor else 0,
            "held_frames": int(c["held"].sum()) if cfg.w_touch > 0 else 0,
            "silhouette_per_frame": per_frame}
    return ObjectFit(r, t.detach().numpy().astype(np.float64), float(kk), info)
