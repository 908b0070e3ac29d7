"""SIF-Net at test time: one frame and its SMPL-T body → the object pose, visibility and contacts.

As the authors' code: query points around the body centre are moved onto the object
surface along the predicted distance's gradient (p ← p − f·∇f/|∇f|), those that land within
``keep_below`` of it are kept, and their rotations and object centres are pooled by their
geometric median (the rotations as members of one symmetry class, ``class_median``; a few
points far from the truth pull a mean off: on val000–val003 the centre's median error 24.8 →
18.3 cm, docs/sifnet.md), their visibilities averaged. On this CPU the
search starts from fewer points, chosen well: half on the rays of the object mask's pixels
(depth within ±1 m of the body centre, where the field was trained: farther out it is
unreliable), half in the box around the body; only the ``keep`` nearest to the object (one
forward pass, no gradient) are moved. With the floor known (sifnet/floor.py) and the depth
where the mask's lowest pixels meet it beyond the body's span (an object walked up to from
farther than the body's box), a quarter more points start about that depth.

Contacts: SMPL-T vertices whose predicted object distance is under ``contact_below`` and
found object points whose predicted human distance is under it, paired by body part.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.geometry.rotations import nearest_rotation
from vistracker_ros.objects.contacts import Contacts
from vistracker_ros.runtime.stage import Dropped
from vistracker_ros.sifnet.floor import FloorPlane, FloorTracker, foot_vertices
from vistracker_ros.sifnet.inputs import HALF_EXTENT, Crop, FramePreparer, SifNetInputError
from vistracker_ros.sifnet.model import SIFNet

__all__ = ["PreparedFrame", "SifNetOutput", "SifNetPredictor", "class_median", "geometric_median", "surface_search"]

CONTACT_M = 0.08
# The surface search's defaults (the sifnet node and config/vistracker.yaml start from them):
# starting points, the ones nearest the object that are moved onto it, and their moves.
SEARCH_POINTS, SEARCH_KEEP, SEARCH_STEPS = 2000, 300, 3
# Metres before and behind the depth where the object mask's lowest pixels meet the floor that
# the floor's starting points span (the lowest pixel is the object's near bottom edge: most of it
# lies behind).
FLOOR_SPAN = (0.3, 0.9)


@dataclass
class PreparedFrame:
    """What a frame gives SIF-Net that does not depend on its body: maps from the encoder
    [(1, C, h, w), ...], masks (1, 2, h, w), the crop, the intrinsics, and the object mask's
    pixel coordinates (M, 2) (x, y) for the search's starting rays."""

    maps: list[torch.Tensor]
    masks: torch.Tensor
    crop: Crop
    k: CameraIntrinsics
    object_pixels: np.ndarray


@dataclass
class SifNetOutput:
    """One frame's predictions, camera frame, metres.

    rotation (3, 3), translation (3,): the template → camera pose, None where the object mask
    is empty (visibility 0); visibility in [0, 1];
    object_points (N, 3) found on the object surface, with the predicted human distance
    object_udf_h (N,) and body part object_parts (N,); human_points (M, 3) the SMPL-T vertices,
    with their predicted distance to the human surface human_udf_h (M,), body part human_parts (M,)
    and distance to the object human_udf_o (M,); contacts: the body–object pairs (objects.contacts.Contacts);
    human_surface (M, 3): the SMPL-T vertices moved onto the predicted human surface (the
    predictor's ``human_steps``), None unless asked for."""

    rotation: np.ndarray | None
    translation: np.ndarray | None
    visibility: float
    object_points: np.ndarray
    object_udf_h: np.ndarray
    object_parts: np.ndarray
    human_points: np.ndarray
    human_udf_h: np.ndarray
    human_parts: np.ndarray
    human_udf_o: np.ndarray
    contacts: Contacts | None
    human_surface: np.ndarray | None = None

    def contact_parts(self) -> list[str]:
        return [] if self.contacts is None else self.contacts.part_names()


def surface_search(field, points: torch.Tensor, steps: int) -> torch.Tensor:
    """Move points (N, 3) onto the zero level set of an unsigned distance field: ``steps`` times
    p ← p − f(p)·∇f/|∇f|. ``field``: (N, 3) → (N,) differentiable distances."""
    p = points.detach().clone()
    for _ in range(steps):
        p.requires_grad_(True)
        f = field(p)
        (grad,) = torch.autograd.grad(f.sum(), p)
        step = f.clamp(min=0)[:, None] * grad / grad.norm(dim=1, keepdim=True).clamp(min=1e-8)
        p = (p - step).detach()
    return p


class SifNetPredictor:
    """SIF-Net with its inputs and its surface search, for one frame at a time.

    Args:
        net: a trained SIFNet (eval mode).
        body_model: the body model the SMPL-T bodies are for (its 'fitting' topology: the
            triplane silhouettes and the contact vertices).
        points: search starting points; keep: how many of them are moved; steps: moves.
        keep_below: metres from the predicted surface within which a point counts (1 cm: the
            authors keep 4 mm, but this CPU-sized field is accurate to about a centimetre, and
            at 4 mm few points remain).
        ray_extent: metres before and behind the body centre that the starting points on the
            object mask's rays span.
        seed: the starting points' random stream (the same frame gives the same output).
        human_steps: moves of the SMPL-T vertices onto the predicted human surface (0: not
            done; `bench sifnet` measures whether that surface is nearer the true body).
    """

    def __init__(self, net: SIFNet, body_model, points: int = SEARCH_POINTS, keep: int = SEARCH_KEEP,
                 steps: int = SEARCH_STEPS, keep_below: float = 0.01, contact_below: float = CONTACT_M,
                 ray_extent: float = 1.0, seed: int = 0, human_steps: int = 0) -> None:
        self.net, self.body_model = net, body_model
        self.human_steps = human_steps
        self.preparer = FramePreparer(body_model, net.config["crop"])
        self.points, self.keep, self.steps = points, keep, steps
        self.keep_below, self.contact_below, self.seed = keep_below, contact_below, seed
        self.ray_extent = ray_extent
        self.vertex_parts = body_model.vertex_parts.numpy()

    def prepare(self, image: np.ndarray, person_mask: np.ndarray, object_mask: np.ndarray,
                k: CameraIntrinsics) -> PreparedFrame:
        """image (H, W, 3) uint8 RGB, masks (H, W) bool. Raises SifNetInputError when both masks are empty."""
        crop, masks, box = self.preparer.image(image, person_mask, object_mask)
        with torch.no_grad():
            maps = self.net.encode_image(torch.from_numpy(crop[None]))
        ys, xs = np.nonzero(object_mask)
        return PreparedFrame(maps, torch.from_numpy(masks[None]), box, k, np.stack([xs, ys], 1).astype(np.float32))

    @property
    def uses_floor(self) -> bool:
        return bool(self.net.config.get("floor"))

    def floor_tracker(self, pitch_deg: float | None = None) -> FloorTracker | None:
        """The floor under a stream's bodies, for ``predict``'s ``floor`` (None: these weights do
        not read one)."""
        return FloorTracker(foot_vertices(self.body_model.vertex_parts.numpy()), pitch_deg) if self.uses_floor else None

    def track_floor(self, tracker: FloorTracker | None, body: dict[str, np.ndarray]):
        """A frame's body into ``tracker`` (``floor_tracker``'s, or None) → (the floor as known
        now or None, the body's posed vertices (V, 3) for ``predict``, posed once)."""
        if tracker is None:
            return None, None
        vertices = self.body_model.posed_vertices(body)
        return tracker.add(vertices), vertices

    def predict(self, frame: PreparedFrame, body: dict[str, np.ndarray], symmetry=None,
                floor: FloorPlane | None = None, vertices: np.ndarray | None = None) -> SifNetOutput:
        """body: one SMPL-T body (BodyParams arrays without the batch axis); symmetry: the
        template's (``objects.Symmetry``), whose members the points' rotations are averaged as one;
        floor: the floor under the SMPL-T bodies so far (``floor_tracker``), None where not found;
        vertices: the body's posed vertices (V, 3) where the caller has them (``track_floor``)."""
        verts = torch.from_numpy(self.body_model.posed_vertices(body) if vertices is None else vertices)
        centre = np.asarray(body["transl"], np.float32)
        k = frame.k
        with torch.no_grad():
            tri = torch.from_numpy(self.preparer.triplane(verts.numpy(), centre)[None])
            floor_in = None if floor is None else torch.from_numpy(floor.as_array()[None])
            feats = self.net.frame_features(frame.maps, frame.masks, tri,
                                            torch.tensor([[k.fx, k.fy, k.cx, k.cy]], dtype=torch.float32),
                                            torch.tensor([[frame.crop.x0, frame.crop.y0, frame.crop.size]], dtype=torch.float32),
                                            torch.from_numpy(centre[None]), floor_in)
        query = lambda p: {k: v[0] for k, v in self.net.query(feats, p[None]).items()}  # noqa: E731
        human = self._human(query, verts)
        surface = (surface_search(lambda p: query(p)["udf_h"], verts, self.human_steps).numpy()
                   if self.human_steps > 0 else None)
        if not len(frame.object_pixels):
            return SifNetOutput(None, None, 0.0, np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), *human, None,
                                surface)
        rng = np.random.default_rng(self.seed)
        start = torch.from_numpy(self._starts(rng, frame, centre, floor if self.uses_floor else None))
        found, out, kept = self._search(query, start)
        rot = class_median(out["rotation"][kept], symmetry).numpy().astype(np.float64)
        transl = centre + geometric_median(out["centre"][kept]).numpy()
        vis = float(out["visibility"][kept].mean().clamp(0, 1))
        obj_pts, obj_h = found[kept].numpy(), out["udf_h"][kept].numpy()
        obj_parts = out["parts"][kept].argmax(-1).numpy()
        contacts = self._contacts(verts.numpy(), human[3], obj_pts, obj_h, obj_parts)
        return SifNetOutput(rot, transl, vis, obj_pts, obj_h, obj_parts, *human, contacts, surface)

    def _search(self, query, start: torch.Tensor):
        """The surface search from ``start`` (N, 3): the ``keep`` nearest the object (one pass)
        moved onto it → (their places, the field there, the indices of those within
        ``keep_below`` of it, else the 10 nearest)."""
        with torch.no_grad():
            f0 = torch.cat([query(c)["udf_o"] for c in torch.split(start, 2000)])
        nearest = start[torch.argsort(f0)[:self.keep]]
        found = surface_search(lambda p: query(p)["udf_o"], nearest, self.steps)
        with torch.no_grad():
            out = query(found)
        f = out["udf_o"]
        kept = torch.nonzero(f < self.keep_below)[:, 0]
        if len(kept) < 10:   # too few on the surface: the 10 nearest to it still say where it is
            kept = torch.argsort(f)[:10]
        return found, out, kept

    def _starts(self, rng: np.random.Generator, frame: PreparedFrame, centre: np.ndarray,
                floor: FloorPlane | None = None) -> np.ndarray:
        """→ starting points (N, 3) float32: ``points``, and a quarter more about the floor's depth."""
        n_ray = self.points // 2
        k = frame.k

        def on_rays(n, depth, nearer, farther):   # n points on object-mask rays, depth − nearer … depth + farther
            px = frame.object_pixels[rng.integers(len(frame.object_pixels), size=n)] + rng.uniform(-0.5, 0.5, (n, 2))
            z = np.maximum(depth + rng.uniform(-nearer, farther, n), 0.2)
            return np.stack([(px[:, 0] - k.cx) / k.fx * z, (px[:, 1] - k.cy) / k.fy * z, z], 1)

        # Along the rays, ±ray_extent m around the body's depth: an object a few steps away too.
        parts = [on_rays(n_ray, centre[2], self.ray_extent, self.ray_extent),
                 centre + rng.uniform(-HALF_EXTENT, HALF_EXTENT, (self.points - n_ray, 3))]
        base = self._floor_depth(frame, floor)
        if base is not None and abs(base - centre[2]) > self.ray_extent:
            # A quarter more about where the mask's lowest pixels meet the floor, where that lies
            # beyond the body's span (within it, the span holds that depth already).
            n = self.points // 4
            parts.append(on_rays(n, base, *FLOOR_SPAN))
        return np.concatenate(parts).astype(np.float32)

    @staticmethod
    def _floor_depth(frame: PreparedFrame, floor: FloorPlane | None) -> float | None:
        """The depth (m) where the rays of the object mask's lowest pixels (its lowest 2 %) meet
        the floor; None without a floor, or where they do not meet it in front of the camera."""
        if floor is None:
            return None
        px = frame.object_pixels
        low = px[px[:, 1] >= np.quantile(px[:, 1], 0.98)]
        k = frame.k
        rays = np.stack([(low[:, 0] - k.cx) / k.fx, (low[:, 1] - k.cy) / k.fy, np.ones(len(low))], 1)
        z = float(np.median(floor.ray_depths(rays)))
        return z if 0.3 < z < 20.0 else None

    def _human(self, query, verts: torch.Tensor):
        """The field at the SMPL-T vertices: the vertices, their distances to the predicted human
        surface, their predicted parts and their distances to the object (what the joint
        optimisation's body and contact terms read)."""
        with torch.no_grad():
            out = query(verts)
        return (verts.numpy(), out["udf_h"].clamp(min=0).numpy(), out["parts"].argmax(-1).numpy(),
                out["udf_o"].clamp(min=0).numpy())

    def _contacts(self, verts: np.ndarray, udf_o: np.ndarray, obj_pts: np.ndarray, obj_h: np.ndarray,
                  obj_parts: np.ndarray) -> Contacts:
        """Body vertices near the object paired with object points near the body, of the same part."""
        near_body = np.flatnonzero(udf_o < self.contact_below)
        near_obj = np.flatnonzero(obj_h < self.contact_below)
        body_i, obj_i = [], []
        for part in np.unique(self.vertex_parts[near_body]):
            candidates = near_obj[obj_parts[near_obj] == part]
            if not len(candidates):
                continue
            for v in near_body[self.vertex_parts[near_body] == part]:
                body_i.append(v)
                obj_i.append(candidates[np.argmin(np.linalg.norm(obj_pts[candidates] - verts[v], axis=1))])
        body_i, obj_i = np.asarray(body_i, np.int64), np.asarray(obj_i, np.int64)
        return Contacts(body_points=verts[body_i], object_points=obj_pts[obj_i], parts=self.vertex_parts[body_i],
                        distances=udf_o[body_i], signed=udf_o)


def geometric_median(x: torch.Tensor, start: torch.Tensor | None = None, rounds: int = 10, eps: float = 1e-3,
                     project=None) -> torch.Tensor:
    """The point (D,) least far, in sum, from the rows of x (N, D), by Weiszfeld's iteration from
    ``start`` (default: their mean; each round, the mean weighted by 1 / distance, floored at
    ``eps``). ``project`` maps each round's result back where it must lie (onto SO(3) for
    flattened rotations). Written here: neither scipy nor roma has one (scipy's Rotation.mean
    is the L2 mean)."""
    m = x.mean(0) if start is None else start
    for _ in range(rounds):
        w = 1.0 / (x - m).norm(dim=-1).clamp_min(eps)
        m = (w[:, None] * x).sum(0) / w.sum()
        if project is not None:
            m = project(m)
    return m


def class_median(rotations: torch.Tensor, symmetry=None, rounds: int = 3) -> torch.Tensor:
    """The rotation (3, 3) pooled from the points' predicted (N, 3, 3) matrices: their chordal
    geometric median on SO(3). The loss accepts any member of a symmetric template's class (a
    box turned a half turn), so points may answer different members, whose plain mean is none
    of them: each point's member nearest the current estimate (through the loss's weight M) is
    pooled instead, found again each round from the class mean's start."""
    to_so3 = lambda flat: nearest_rotation(flat.reshape(3, 3)).reshape(9)  # noqa: E731
    members = lambda m: rotations   # noqa: E731
    estimate = nearest_rotation(rotations.mean(0))
    if symmetry is not None and symmetry.kind not in ("none", "spherical"):
        from vistracker_ros.sifnet.dataset import nearest_members

        members = lambda m: nearest_members(rotations, m, symmetry)  # noqa: E731
        for _ in range(rounds):      # the class mean: the median's start
            estimate = nearest_rotation(members(estimate).mean(0))
    for _ in range(rounds):          # its median, the members chosen again about it
        flat = members(estimate).reshape(-1, 9)
        estimate = geometric_median(flat, estimate.reshape(9), rounds=4, project=to_so3).reshape(3, 3)
    return estimate


class SifNetStream:
    """SIF-Net as an online stage (``runtime.OnlineStage``): ``push(stamp, (frame, body))`` with a
    frame's image and masks (a dict: image, person_mask, object_mask, k) and its SMPL-T body →
    [(stamp, SifNetOutput)] at once, or ``Dropped`` when both masks are empty. Frames are
    independent, but for the floor under the bodies so far (``SifNetPredictor.floor_tracker``);
    symmetry: the template's (``SifNetPredictor.predict``); pitch_deg: the camera's, where known."""

    pending = 0

    def __init__(self, predictor: SifNetPredictor, symmetry=None, pitch_deg: float | None = None) -> None:
        self.predictor, self.symmetry = predictor, symmetry
        self.floor = predictor.floor_tracker(pitch_deg)

    def push(self, stamp_ns: int, inputs) -> list:
        frame, body = inputs
        floor, vertices = self.predictor.track_floor(self.floor, body)
        try:
            prepared = self.predictor.prepare(frame["image"], frame["person_mask"], frame["object_mask"], frame["k"])
        except SifNetInputError:
            return [(stamp_ns, Dropped("person and object masks empty"))]
        return [(stamp_ns, self.predictor.predict(prepared, body, self.symmetry, floor, vertices))]

    def flush(self) -> list:
        return []
