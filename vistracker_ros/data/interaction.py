"""Turn a program's plan into a world-frame interaction: body parameters, object poses, contacts.

Order matters: the body's posture gives its root height (feet on the floor, or the seat
under it), the root trajectory places carried and pushed objects, and the hand IK then
puts the palms on the grip points of the placed object.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation, Slerp

from vistracker_ros.body import BodyParams
from vistracker_ros.body.anny_body import AnnyBody
from vistracker_ros.body.parts import PART_NAMES
from vistracker_ros.data.ik import SIDES, HandIK, HandTargets
from vistracker_ros.data.motion import yaw_matrix
from vistracker_ros.data.programs import Plan
from vistracker_ros.objects import ObjectTemplate
from vistracker_ros.objects.surface import SurfaceDistance

__all__ = ["Interaction", "body_front", "realise"]

_ARM_JOINTS = tuple(f"{s}_{j}" for s in SIDES for j in ("collar", "shoulder", "elbow", "wrist"))


@dataclass
class Interaction:
    """A realised interaction in the world frame (y up, floor y = 0).

    Attributes:
        params: world-frame body parameters of T frames (numpy arrays of BodyParams fields).
        object_rotation: (T, 3, 3), object_translation: (T, 3), template → world.
        hand_weight: (T, 2) how far the IK pulled each hand onto its grip (1: in contact).
        ik_residual: (T, 2) metres between each solved palm and its target (0 where not solved).
        phase: T phase labels.
        seat: whether the body sits on the object.
    """

    params: dict[str, np.ndarray]
    object_rotation: np.ndarray
    object_translation: np.ndarray
    hand_weight: np.ndarray
    ik_residual: np.ndarray
    phase: list[str]
    seat: bool


def body_front(model: AnnyBody, shape: np.ndarray) -> float:
    """How far the torso and arms reach in front of the root (canonical +z), metres."""
    params = model.rest_params(1)
    params.shape = torch.as_tensor(shape, dtype=torch.float32)[None]
    with torch.no_grad():
        v = model(params).vertices[0].numpy()
    torso = model.vertex_parts.numpy() == PART_NAMES.index("torso")
    return float(v[torso, 2].max())


def _settle(model: AnnyBody, params: BodyParams, seat_top: float | None, sit: np.ndarray) -> np.ndarray:
    """Root heights (T,) that put the lowest vertex on the floor, or the seat under the body."""
    with torch.no_grad():
        v = model(params).vertices.numpy()
    y = -v[..., 1].min(1)
    if seat_top is not None:
        parts = model.vertex_parts.numpy()
        seat_parts = np.isin(parts, [PART_NAMES.index(p) for p in ("torso", "upper_left_leg", "upper_right_leg")])
        y_seat = seat_top - v[:, seat_parts, 1].min(1)
        y = np.where(sit > 0.05, np.maximum(y, y_seat), y)
    return y


def _to_world(mode, root_r: np.ndarray, root_t: np.ndarray, template_v: np.ndarray):
    kind = mode[0]
    if kind == "floor":
        return mode[1], mode[2]
    if kind == "carry":
        return root_r @ mode[1], root_t + root_r @ mode[2]
    if kind == "push":
        r = root_r @ mode[1]
        t = root_t + root_r @ mode[2]
        t[1] = -(template_v @ r.T)[:, 1].min()
        return r, t
    raise ValueError(f"unknown object mode {kind!r}")


def _blend(a, b, w):
    ra, ta = a
    rb, tb = b
    slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([ra, rb])))
    return slerp([w]).as_matrix()[0], (1 - w) * ta + w * tb


PUT_MIN_FRAMES = 15   # the fewest frames an object takes from the hands to the floor (half a second)


def _object_track(plan: Plan, root_r, root_t, template_v):
    t_count = len(root_t)
    rot, trans = np.zeros((t_count, 3, 3)), np.zeros((t_count, 3))
    follow = np.zeros(t_count)   # how far the object follows the hands (0: it rests on the floor)
    floor_bound = np.zeros(t_count, bool)
    placed = None
    modes = plan.script.mode
    for i in range(t_count):
        mode = modes[i]
        kind = mode[0]
        if kind == "blend":
            a = _to_world(mode[1], root_r[i], root_t[i], template_v)
            b = _to_world(mode[2], root_r[i], root_t[i], template_v)
            rot[i], trans[i] = _blend(a, b, mode[3])
            follow[i] = mode[3] if mode[1][0] == "floor" else 1 - mode[3]
            if "push" in (mode[1][0], mode[2][0]):
                # Tipped from resting to pushed: it pivots on the floor, where the hands cannot lift it.
                trans[i][1] = -(template_v @ rot[i].T)[:, 1].min()
                floor_bound[i] = True
        elif kind == "put":
            # Down onto the floor below where the object is at the end of the phase, upright.
            end = i
            while end + 1 < t_count and modes[end + 1][0] == "put":
                end += 1
            if placed is None:
                r_end, t_end = _to_world(mode[1], root_r[end], root_t[end], template_v)
                yaw = np.arctan2(r_end[0, 2], r_end[2, 2])
                r0 = yaw_matrix(yaw)
                placed = (r0, np.array([t_end[0], -(template_v @ r0.T)[:, 1].min(), t_end[2]]))
                start = i
            # A put-down the sequence's end cuts short stops partway down, not dropped to the floor;
            # one followed by frames at rest reaches it.
            w = (i - start + 1) / (max(end - start + 1, PUT_MIN_FRAMES) if end == t_count - 1 else end - start + 1)
            w = w * w * (3 - 2 * w)
            rot[i], trans[i] = _blend(_to_world(mode[1], root_r[i], root_t[i], template_v), placed, w)
            follow[i] = 1 - w
        elif kind == "placed":
            pass   # where the frame before each run left it: _place_where_left, below
        elif kind == "ball":
            _, u, hand_y, side, ahead = mode
            radius = np.ptp(template_v[:, 1]) / 2
            top = root_t[i][1] + hand_y - radius
            fall = (2 * u) ** 2 if u < 0.5 else (2 * (1 - u)) ** 2
            rot[i] = root_r[i]
            trans[i] = root_t[i] + root_r[i] @ np.array([side, 0.0, ahead])
            trans[i][1] = top - (top - radius) * fall
            follow[i] = 1.0
        else:
            rot[i], trans[i] = _to_world(mode, root_r[i], root_t[i], template_v)
            follow[i] = 1.0 if kind in ("carry", "push") else 0.0
            floor_bound[i] = kind == "push"
    _place_where_left(plan, rot, trans, template_v)
    return rot, trans, follow, floor_bound


SETTLE_FRAMES = 8   # a tipped object let go falls back onto its base in this many frames


def _let_go(rotation, translation, template_v, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The pose k frames (0, 1, ...) after an object is let go at (rotation, translation): on
    the floor and, tilted (a suitcase dragged on its wheels), turned back onto its base over
    SETTLE_FRAMES frames by the least turn that stands its up axis y vertical, faster as it falls."""
    upright = Rotation.align_vectors([[0.0, 1.0, 0.0]], [rotation[:, 1]])[0]
    w = min(1.0, (k + 1) / SETTLE_FRAMES) ** 2
    r = (Rotation.from_rotvec(upright.as_rotvec() * w) * Rotation.from_matrix(rotation)).as_matrix()
    return r, np.array([translation[0], -(template_v @ r.T)[:, 1].min(), translation[2]])


def _place_where_left(plan: Plan, rot, trans, template_v) -> None:
    """Each run of resting ('placed') frames from the pose of the frame before it (``_let_go``):
    in ``_object_track``, and again once the hands are followed (a dragged object that followed
    them 35 cm off its scripted path would otherwise jump back when let go)."""
    modes = plan.script.mode
    for i in range(1, len(trans)):
        if modes[i][0] != "placed":
            continue
        if modes[i - 1][0] != "placed":
            left, since = (rot[i - 1].copy(), trans[i - 1].copy()), i
        rot[i], trans[i] = _let_go(*left, template_v, i - since)


def _solve_strided(ik: HandIK, params: BodyParams, points, normals, active, clearance_for, stride: int = 3):
    """IK on every ``stride``-th frame (and the last), arm joints slerped in between.

    Motion at 30 fps is smooth enough that interpolated arms start close to their targets;
    a short polish on every frame finishes them, at a fraction of the cost of solving all.
    """
    b = params.batch_size
    keep = np.unique(np.r_[np.arange(0, b, stride), b - 1])
    sub = BodyParams(*(getattr(params, f)[keep] for f in ("global_orient", "body_pose", "transl", "shape")))

    solved, res = ik.solve(sub, HandTargets(points[keep], normals[keep], active[keep], clearance_for(keep)))
    body_pose = params.body_pose.clone()
    names = ik.model.joint_names
    for joint in _ARM_JOINTS:
        j = names.index(joint)
        if b == 1:  # a one-frame segment (short sequences): nothing to interpolate
            body_pose[:, j] = solved.body_pose[:, j]
            continue
        rots = Rotation.from_rotvec(solved.body_pose[:, j].numpy().astype(np.float64))
        body_pose[:, j] = torch.as_tensor(Slerp(keep, rots)(np.arange(b)).as_rotvec(), dtype=torch.float32)
    residual = np.zeros((b, 2))
    residual[keep] = res
    return BodyParams(params.global_orient, body_pose, params.transl, params.shape), residual


# The clearance shifts are smoothed over this many frames (Gaussian σ): the mean normal of the
# body vertices inside an object turns from frame to frame, and a shift found per frame swung
# a carried box by 25 cm in one frame (test000 of the benchmark, 2026-12-25).
CLEAR_SMOOTH_FRAMES = 3.0
CLEAR_PASSES = 3


def _clearance(rot, trans, vertices, surface: SurfaceDistance, floor_bound: bool, margin: float) -> np.ndarray:
    """(3,) the shift that takes one frame's object out of the body (along the object normals
    where body vertices sink in, a few rounds), zero where none does."""
    total = np.zeros(3)
    for _ in range(3):
        local = (vertices - (trans + total)) @ rot
        near = np.flatnonzero(np.all(np.abs(local) < np.abs(surface.bounds).max(0) + 0.05, axis=1))
        if not len(near):
            break
        d, _, n = surface.closest(local[near])
        inside = d < 0
        if not inside.any():
            break
        away = -(rot @ n[inside].mean(0))
        away /= max(np.linalg.norm(away), 1e-9)
        shift = away * (margin - d[inside].min())
        if floor_bound:
            shift[1] = 0.0
        total += shift
    return total


def _clear_body(rot, trans, vertices, surface: SurfaceDistance, follow, floor_bound, margin: float = 0.015) -> None:
    """Slide a held object out of the body, smoothly over time: each pass finds every held
    frame's shift out of the body, smooths the shifts along the frames given (those the hands
    engage) and applies them, scaled by ``follow``; the next pass removes what the smoothing left.

    The margin covers the full mesh, which bulges a little beyond the fitting one used here.
    """
    held = np.flatnonzero(follow > 0)
    if not len(held):
        return
    for _ in range(CLEAR_PASSES):
        need = np.zeros((len(trans), 3))
        for i in held:
            need[i] = _clearance(rot[i], trans[i], vertices[i], surface, bool(floor_bound[i]), margin)
        if not need.any():
            break
        smooth = gaussian_filter1d(need, CLEAR_SMOOTH_FRAMES, axis=0, mode="nearest")
        trans[held] += follow[held, None] * smooth[held]


def _follow_hands(rot, trans, grip, palms, palm_normals, active, follow, floor_bound, standoff):
    """Move the object rigidly so its grip points meet the palms the IK reached.

    Two hands: the shortest turn that lays the line between the grip points along the line
    between the palms, then a roll about that line by the angle between the grip normals and
    the palm normals, as far as the normals cross the line. A side grip's normals lie along
    the line and say nothing about the roll; a best rigid fit of such collinear points would
    pick an arbitrary roll in each frame and spin the object in the hands. One hand: a
    translation. Scaled by ``follow``; a floor-bound (pushed) object only slides.
    """
    for i in np.flatnonzero((follow > 0) & active.any(1)):
        surf = (rot[i] @ grip.points.T).T + trans[i]                  # (2, 3) where the hands should be
        reached = palms[i] + standoff * palm_normals[i]               # (2, 3) where the surface should be
        hands = np.flatnonzero(active[i])
        if len(hands) == 2 and not floor_bound[i]:
            line = Rotation.align_vectors((reached[1] - reached[0])[None], (surf[1] - surf[0])[None])[0]
            axis = reached[1] - reached[0]
            axis /= max(np.linalg.norm(axis), 1e-9)
            inward = line.apply((rot[i] @ grip.normals.T).T)
            across = lambda v: v - np.outer(v @ axis, axis)  # noqa: E731
            u, w = across(inward), across(palm_normals[i])
            # The hands' roll, each weighted by how far both its normals cross the line, and
            # faded out where they barely do (there the angle is noise).
            sine, cosine = (np.cross(u, w) @ axis).sum(), np.einsum("kj,kj->", u, w)
            roll = np.arctan2(sine, cosine) * min(1.0, np.hypot(sine, cosine) / 0.5)
            delta = Rotation.from_rotvec(axis * roll) * line
            delta = Rotation.from_rotvec(delta.as_rotvec() * follow[i])
            centre = surf.mean(0) - trans[i]
            shift = reached.mean(0) - trans[i] - delta.apply(centre)
            rot[i] = delta.as_matrix() @ rot[i]
            trans[i] = trans[i] + follow[i] * shift
        else:
            shift = (reached[hands] - surf[hands]).mean(0)
            if floor_bound[i]:
                shift[1] = 0.0
            trans[i] = trans[i] + follow[i] * shift


def realise(plan: Plan, model: AnnyBody, shape: np.ndarray, style: np.ndarray, template: ObjectTemplate,
            surface: SurfaceDistance, ik: HandIK | None = None, output_model: AnnyBody | None = None) -> Interaction:
    """World-frame body and object of a plan; ``model`` is the fitting-resolution Anny, and
    ``output_model`` (default: the same) the one whose feet are put on the floor.

    ``shape``: (S,) phenotype; ``style``: (4,) posture scales (see Timeline.joint_rotations).
    """
    template_v = template.vertices
    tl = plan.timeline
    a = tl.arrays()
    t_count = len(tl)
    pose = tl.joint_rotations(style)
    root_r = yaw_matrix(a["heading"])    # the heading frame carried objects move with
    pitch = Rotation.from_rotvec(np.outer(tl.pelvis_pitch(style), [1.0, 0.0, 0.0]))
    params = BodyParams.from_numpy({
        "global_orient": (Rotation.from_matrix(root_r) * pitch).as_rotvec(),
        "body_pose": pose,
        "transl": np.stack([a["root_xz"][:, 0], np.zeros(t_count), a["root_xz"][:, 1]], 1),
        "shape": np.repeat(np.asarray(shape, np.float32)[None], t_count, 0),
    })
    seat_top = plan.seat["top"] if plan.seat else None
    heights = _settle(output_model or model, params, seat_top, a["sit"])
    params.transl[:, 1] = torch.as_tensor(heights, dtype=torch.float32)
    root_t = params.transl.numpy().astype(np.float64)
    rot, trans, follow, floor_bound = _object_track(plan, root_r, root_t, template_v)

    weight = np.asarray(plan.script.grip_weight, np.float64).reshape(t_count, 2)
    grip = plan.script.grip
    ik_residual = np.zeros((t_count, 2))
    if grip is not None and (weight > 0).any():
        hands = np.asarray(grip.hands, bool)
        weight = weight * hands
        rows = np.flatnonzero((weight > 0).any(1))
        ik = ik or HandIK(model)
        standoff = ik.standoff if grip.standoff is None else grip.standoff
        normals = np.einsum("tij,kj->tki", rot[rows], grip.normals)
        points = np.einsum("tij,kj->tki", rot[rows], grip.points) + trans[rows, None] - standoff * normals
        sub = BodyParams(*(getattr(params, f)[rows] for f in ("global_orient", "body_pose", "transl", "shape")))
        r_rows, t_rows = rot[rows], trans[rows]

        def clearance_for(keep: np.ndarray):
            """Signed distances and outward normals of (len(keep), P, 3) world points, for those rows."""
            def clearance(p: np.ndarray):
                r, t = r_rows[keep], t_rows[keep]
                local = np.einsum("bji,bpj->bpi", r, p - t[:, None])
                d, _, n = surface.closest(local.reshape(-1, 3))
                return d.reshape(p.shape[:2]), np.einsum("bij,bpj->bpi", r, n.reshape(p.shape))
            return clearance

        solved, residual = _solve_strided(ik, sub, points, normals, weight[rows] > 0, clearance_for)
        # Where the IK fell short, the held object follows the hands; then solve again.
        with torch.no_grad():
            vertices, bones = model.bone_poses(solved)
            palms, palm_normals = ik.palms(vertices, bones, model.rest_bone_poses(solved.shape))
        _follow_hands(r_rows, t_rows, grip, palms.numpy(), palm_normals.numpy(), weight[rows] >= 0.999,
                      follow[rows], floor_bound[rows], standoff)
        _clear_body(r_rows, t_rows, vertices.numpy(), surface, follow[rows], floor_bound[rows])
        rot[rows], trans[rows] = r_rows, t_rows
        _place_where_left(plan, rot, trans, template_v)
        r_rows, t_rows = rot[rows], trans[rows]
        normals = np.einsum("tij,kj->tki", r_rows, grip.normals)
        points = np.einsum("tij,kj->tki", r_rows, grip.points) + t_rows[:, None] - standoff * normals
        solved, residual = _solve_strided(ik, solved, points, normals, weight[rows] > 0, clearance_for)
        # A few iterations on every frame polish the interpolated ones.
        solved, residual = ik.solve(solved, HandTargets(points, normals, weight[rows] > 0,
                                                        clearance_for(np.arange(len(rows)))), iterations=3)
        names = model.joint_names
        for k, side in enumerate(SIDES):
            w = weight[rows, k]
            for joint in _ARM_JOINTS[4 * k:4 * k + 4]:
                j = names.index(joint)
                base = Rotation.from_rotvec(params.body_pose[rows, j].numpy())
                target = Rotation.from_rotvec(solved.body_pose[:, j].numpy())
                # Per-frame slerp from the posture to the IK solution.
                delta = (base.inv() * target).as_rotvec() * w[:, None]
                blended = (base * Rotation.from_rotvec(delta)).as_rotvec()
                params.body_pose[rows, j] = torch.as_tensor(blended, dtype=torch.float32)
        ik_residual[rows] = residual
    return Interaction(params=params.numpy(), object_rotation=rot, object_translation=trans,
                       hand_weight=weight, ik_residual=ik_residual, phase=list(tl.phase), seat=plan.script.seat)
