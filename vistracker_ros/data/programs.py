"""Interaction programs: scripted human–object interactions with approach, grasp, move, release.

A program writes a body Timeline (motion.py) and an object script: for each phase, where
the object is (resting on the floor, carried in the body's root frame, pushed along the
floor, bounced) and which hands grip it where. The engine turns the script into world
poses once the body's root trajectory is known, then the hand IK puts the palms on the
grip points, so in contact phases the object moves with the hands.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from vistracker_ros.data.motion import Timeline, heading_of, yaw_matrix
from vistracker_ros.objects import ObjectTemplate

__all__ = ["PROGRAMS", "Grip", "ObjectScript", "Program", "programs_for"]


@dataclass
class Grip:
    """Contact points on the object surface: (2, 3) points and inward normals in the template frame, per hand."""

    points: np.ndarray
    normals: np.ndarray
    hands: tuple[bool, bool]   # (left, right) in use
    # Palm-to-surface distance; None: the IK's default, for flat faces. Fingers curl round a
    # bar, an edge or a ball, so those grips hold the palm closer.
    standoff: float | None = None


@dataclass
class ObjectScript:
    """Per frame: the object's mode and the hands' grip.

    mode[i] is ('floor', R, t) for a world pose, ('carry', R_off, t_off) for a pose in the
    root's heading frame, ('blend', a, b, w) between two of those, ('push', R_off, t_off)
    for a root-relative pose kept on the floor, or ('world', R, t) set by the program.
    grip_weight[i] ∈ [0, 1] per hand ramps the IK in and out.
    """

    mode: list = field(default_factory=list)
    grip: Grip | None = None
    grip_weight: list = field(default_factory=list)
    seat: bool = False        # the body sits on the object (contact by the seat, not the hands)


@dataclass
class Plan:
    timeline: Timeline
    script: ObjectScript
    seat: dict | None = None   # {'top': y} when the body sits on the object

    def fit(self, frames: int) -> "Plan":
        """Exactly ``frames`` frames: cut, or pad by holding the last state."""
        self.timeline.fit(frames)
        s = self.script
        s.mode = (s.mode + [s.mode[-1]] * frames)[:frames]
        s.grip_weight = (s.grip_weight + [s.grip_weight[-1]] * frames)[:frames]
        return self


@dataclass(frozen=True)
class Program:
    name: str
    categories: tuple[str, ...]
    build: Callable[["Context"], Plan]


@dataclass
class Context:
    """What a program may use: seeded randomness, the object, the frame budget."""

    rng: np.random.Generator
    template: ObjectTemplate
    frames: int
    fps: float
    body_front: float = 0.15   # how far the torso reaches in front of the root, metres

    def seconds(self, fraction: float) -> int:
        return max(2, int(round(fraction * self.frames)))

    @property
    def extent(self) -> np.ndarray:
        return np.ptp(self.template.vertices, axis=0)

    def floor_pose(self, xz, psi: float, rotation=None) -> tuple:
        """A resting pose on the floor at (x, z) with heading ψ (optionally tipped by ``rotation``)."""
        r = yaw_matrix(psi) @ (np.eye(3) if rotation is None else rotation)
        lowest = (self.template.vertices @ r.T)[:, 1].min()
        return ("floor", r, np.array([xz[0], -lowest, xz[1]]))

    def surface_point(self, query) -> tuple[np.ndarray, np.ndarray]:
        """Closest template surface point to a template-frame query, and its outward normal."""
        from vistracker_ros.objects.surface import SurfaceDistance

        if not hasattr(self, "_surface"):
            self._surface = SurfaceDistance(self.template, samples=8000, seed=0)
        _, p, n = self._surface.closest(np.asarray(query, float)[None])
        return p[0], n[0]

    def grip(self, queries, hands=(True, True), normals=None, standoff=None) -> Grip:
        """Grip from (2, 3) template-frame query points (left, right): palms on the closest surface."""
        points, inward = np.zeros((2, 3)), np.zeros((2, 3))
        for k, q in enumerate(queries):
            p, n = self.surface_point(q)
            inward[k] = -n if normals is None else normals[k]
            points[k] = p
        return Grip(points, inward, hands, standoff)


BAR_STANDOFF = 0.015    # palm to a handle bar or a ball's top, metres
EDGE_STANDOFF = 0.02    # palm to a top edge


def _ramp(n: int, up: bool) -> list[float]:
    s = np.linspace(0, 1, n + 2)[1:-1]
    return list(s if up else 1 - s)


def _side_grip(ctx: Context, height: float = 0.0, depth: float = 0.0) -> Grip:
    """Both palms on the object's left and right (template ±x) faces."""
    v = ctx.template.vertices
    x = np.abs(v[:, 0]).max() + 0.1
    y = v[:, 1].min() + (0.5 + height) * np.ptp(v[:, 1])
    # The body's left is the template's +x when the body faces the template's +z.
    return ctx.grip([(x, y, depth), (-x, y, depth)])


def _top_handle_grip(ctx: Context) -> Grip:
    """The right palm facing down onto the top of the object (its handle, in the template frame)."""
    top = ctx.template.vertices[:, 1].max()
    return ctx.grip([(0.0, top + 0.05, 0.0)] * 2, hands=(False, True), normals=[(0.0, -1.0, 0.0)] * 2,
                    standoff=BAR_STANDOFF)


def _carry_offset(ctx: Context, height: float, extra: float = 0.0) -> tuple:
    """Carried in front: template +z along the heading, clear of the chest."""
    half_depth = 0.5 * ctx.extent[2]
    return ("carry", np.eye(3), np.array([0.0, height, ctx.body_front + 0.04 + half_depth + extra]))


def _approach_point(obj_xz, psi_o: float, distance: float) -> np.ndarray:
    """A floor point ``distance`` behind the object along its −z, facing its +z."""
    return np.asarray(obj_xz) - distance * np.array([np.sin(psi_o), np.cos(psi_o)])


def _start(ctx: Context, target_xz, psi_hint: float) -> Timeline:
    rng = ctx.rng
    away = psi_hint + np.pi + rng.uniform(-1.2, 1.2)
    start = np.asarray(target_xz) + rng.uniform(1.8, 2.8) * np.array([np.sin(away), np.cos(away)])
    tl = Timeline(ctx.fps, rng, stride=rng.uniform(1.1, 1.45), arm_swing=rng.uniform(0.2, 0.5))
    return tl.start(start, heading_of(np.asarray(target_xz) - start) + rng.uniform(-0.5, 0.5))


def _extend(script: ObjectScript, n: int, mode, weight) -> None:
    """``n`` frames of one object mode; ``weight`` is (left, right) or a function of the frame
    index and ``n``."""
    script.mode += [mode] * n
    script.grip_weight += [list(weight)] * n if not callable(weight) else [weight(i, n) for i in range(n)]


def _ramp_weight(up: bool, hands=(True, True)):
    """Grip weights that rise (or fall) linearly over a segment, for the hands in use."""
    return lambda i, n: [float(_ramp(n, up)[i]) * h for h in hands]


def _away_point(ctx: Context, xz, psi: float, distance=(1.2, 2.0)) -> np.ndarray:
    a = psi + ctx.rng.uniform(-2.0, 2.0)
    return np.asarray(xz) + ctx.rng.uniform(*distance) * np.array([np.sin(a), np.cos(a)])


def _carry_phases(ctx: Context, tl: Timeline, script: ObjectScript, n: list[int], stand, psi_o: float, floor0,
                  low: float, hands: tuple[bool, bool], make_carry, carry_range, grasp_reach: float = 1.0,
                  hanging: bool = False) -> Plan:
    """The seven phases of carrying a floor object: approach, grasp (crouch ``low``, reach),
    lift into the carry pose ``make_carry()`` (a hanging object: arms down), carry along a
    path, put down, release, leave. ``n`` holds the phases' frame counts."""
    def on(w: float) -> list[float]:
        return [w * hands[0], w * hands[1]]

    tl.walk(stand, n[0], "approach", face=psi_o)
    _extend(script, tl.segment, floor0, (0, 0))
    tl.hold(n[1], "grasp", crouch=low, reach=grasp_reach)
    _extend(script, tl.segment, floor0, _ramp_weight(True, hands))
    carry = make_carry()
    tl.hold(n[2], "lift", crouch=0.0, reach=0.0 if hanging else None)
    script.mode += [("blend", floor0, carry, w) for w in np.linspace(0, 1, tl.segment)]
    script.grip_weight += [on(1.0)] * tl.segment
    tl.walk(_away_point(ctx, tl.last[0], tl.last[1], carry_range), n[3], "carry")
    _extend(script, tl.segment, carry, on(1.0))
    tl.hold(n[4], "put_down", crouch=low)
    _extend(script, tl.segment, ("put", carry), on(1.0))
    tl.hold(n[5], "release", crouch=0.0, reach=None if hanging else 0.0)
    _extend(script, tl.segment, ("placed",), _ramp_weight(False, hands))
    tl.walk(_away_point(ctx, tl.last[0], tl.last[1]), n[6], "leave")
    _extend(script, tl.segment, ("placed",), (0, 0))
    return Plan(tl, script)


# --- the programs ---------------------------------------------------------------------------

def lift_and_carry(ctx: Context) -> Plan:
    """Walk to an object on the floor, crouch, lift it, carry it along a path, put it down, leave."""
    rng = ctx.rng
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    grip = _side_grip(ctx)
    stand = _approach_point(obj_xz, psi_o, 0.5 * ctx.extent[2] + rng.uniform(0.3, 0.36))
    tl = _start(ctx, stand, psi_o)
    low = float(np.clip(1.4 - 1.2 * ctx.extent[1], 0.7, 1.3))  # deeper for low objects
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.3, 1.3, 4, 1.3, 1, 2]) * 0.98]
    return _carry_phases(ctx, tl, ObjectScript(grip=grip), n, stand, psi_o, ctx.floor_pose(obj_xz, psi_o), low,
                         (True, True), lambda: _carry_offset(ctx, rng.uniform(0.0, 0.15)), (1.0, 2.2))


def push_and_pull(ctx: Context) -> Plan:
    """Walk behind a floor object, put both hands on its back top edge, push it, pull it back."""
    rng = ctx.rng
    v = ctx.template.vertices
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    half_depth = 0.5 * ctx.extent[2]
    top = v[:, 1].max()
    xw = 0.35 * np.abs(v[:, 0]).max() + 0.05
    grip = ctx.grip([(xw, top + 0.05, v[:, 2].min() - 0.05), (-xw, top + 0.05, v[:, 2].min() - 0.05)],
                    standoff=EDGE_STANDOFF)
    gap = half_depth + rng.uniform(0.32, 0.42)
    stand = _approach_point(obj_xz, psi_o, gap)
    tl = _start(ctx, stand, psi_o)
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.2, 3, 2.5, 1.2, 1.5]) * 0.98]
    script = ObjectScript(grip=grip)
    floor0 = ctx.floor_pose(obj_xz, psi_o)
    height = float(np.ptp(v[:, 1]))            # the edge's height above the floor
    crouch = float(np.clip(1.3 * (1.0 - height), 0.0, 1.1))
    tl.walk(stand, n[0], "approach", face=psi_o)
    _extend(script, tl.segment, floor0, (0, 0))
    tl.hold(n[1], "grasp", crouch=crouch, reach=0.8)
    _extend(script, tl.segment, floor0, _ramp_weight(True))
    push = ("push", np.eye(3), np.array([0.0, 0.0, gap]))
    ahead = tl.last[0] + rng.uniform(0.8, 1.6) * np.array([np.sin(psi_o), np.cos(psi_o)])
    ahead += rng.uniform(-0.4, 0.4) * np.array([np.cos(psi_o), -np.sin(psi_o)])
    tl.walk(ahead, n[2], "push")
    _extend(script, tl.segment, push, (1, 1))
    back = tl.last[0] - rng.uniform(0.4, 0.8) * np.array([np.sin(tl.last[1]), np.cos(tl.last[1])])
    tl.walk(back, n[3], "pull", backwards=True)
    _extend(script, tl.segment, push, (1, 1))
    tl.hold(n[4], "release", crouch=0.0, reach=0.0)
    _extend(script, tl.segment, ("placed",), _ramp_weight(False))
    tl.walk(_away_point(ctx, tl.last[0], tl.last[1]), n[5], "leave")
    _extend(script, tl.segment, ("placed",), (0, 0))
    return Plan(tl, script)


def sit_and_stand(ctx: Context) -> Plan:
    """Walk to a seat, turn, sit down, stay, get up and walk away."""
    rng = ctx.rng
    v = ctx.template.vertices
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    floor0 = ctx.floor_pose(obj_xz, psi_o)
    r, t = floor0[1], floor0[2]
    world = v @ r.T + t
    # The seat: the highest surface near the object's centre line (the backrest is at −z).
    central = np.abs(v[:, 0]) < 0.1
    front = v[:, 2] > v[:, 2].min() + 0.35 * ctx.extent[2] if ctx.template.name.startswith("chair") else central
    seat_top = float(world[central & front, 1].max())
    seat = world[front & (world[:, 1] > seat_top - 0.02)]
    forward = np.array([np.sin(psi_o), np.cos(psi_o)])
    seat_xz = seat[:, [0, 2]].mean(0) + 0.04 * forward
    stand = seat_xz + rng.uniform(0.32, 0.4) * forward
    tl = _start(ctx, stand + 0.4 * forward, psi_o + np.pi)
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.2, 1.5, 3, 1.5, 2.2]) * 0.98]
    script = ObjectScript(seat=True)
    tl.walk(stand, n[0], "approach", face=psi_o)
    tl.turn(psi_o, n[1], "turn")
    tl.hold(n[2], "sit_down", sit=1.0, to_xz=seat_xz)
    tl.hold(n[3], "sit", sway=rng.uniform(0.0, 0.25))
    tl.hold(n[4], "stand_up", sit=0.0, to_xz=stand)
    tl.walk(_away_point(ctx, stand, psi_o), n[5], "leave")
    _extend(script, len(tl) - 1, floor0, (0, 0))
    return Plan(tl, script, seat={"top": seat_top})


def hold_and_turn(ctx: Context) -> Plan:
    """Hold the object in front, turn the whole body (facing away and back), tilt the object."""
    rng = ctx.rng
    grip = _side_grip(ctx)
    tl = Timeline(ctx.fps, rng, stride=rng.uniform(1.1, 1.4)).start(rng.uniform(-0.3, 0.3, 2), rng.uniform(-np.pi, np.pi))
    tl.hold(1, "hold", reach=1.0)
    n = [ctx.seconds(f) for f in rng.dirichlet([2, 3, 2, 3, 2]) * 0.98]
    script = ObjectScript(grip=grip)
    height = rng.uniform(0.0, 0.15)
    psi = tl.last[1]
    for i, ni in enumerate(n):
        if i % 2 == 1:
            psi += rng.choice([-1, 1]) * rng.uniform(1.5, 3.2)
            tl.turn(psi, ni, "turn")
        elif rng.random() < 0.5:
            tl.walk(_away_point(ctx, tl.last[0], psi, (0.3, 1.0)), ni, "walk", face=psi)
        else:
            tl.hold(ni, "hold")
    # Turned in the hands mostly about the vertical: tipping it towards the chest would run
    # it into the body.
    axis = rng.normal(size=3) * np.array([0.3, 1.0, 0.4])
    angle = rng.uniform(0.25, 0.7)
    total = len(tl) - 1
    s = np.sin(np.linspace(0, rng.uniform(1.5, 3.0) * np.pi, total))
    tilts = Rotation.from_rotvec(np.outer(s * angle, axis / np.linalg.norm(axis)))
    base = _carry_offset(ctx, height, extra=0.02)
    script.mode = [("carry", tilts[i].as_matrix(), base[2]) for i in range(total)]
    script.grip_weight = [[1.0, 1.0]] * total
    return Plan(tl, script)


def bounce_ball(ctx: Context) -> Plan:
    """Dribble the ball with one hand (two for a big ball) while walking about and turning."""
    rng = ctx.rng
    radius = 0.5 * ctx.extent[1]
    big = radius > 0.2
    tl = Timeline(ctx.fps, rng, stride=rng.uniform(1.0, 1.3)).start(rng.uniform(-0.4, 0.4, 2), rng.uniform(-np.pi, np.pi))
    tl.hold(1, "hold", reach=0.8 if big else 0.4)
    n = [ctx.seconds(f) for f in rng.dirichlet([2, 2, 2, 2]) * 0.98]
    for i, ni in enumerate(n):
        if i % 2 == 0:
            tl.walk(_away_point(ctx, tl.last[0], tl.last[1], (0.6, 1.5)), ni, "dribble")
        else:
            tl.turn(tl.last[1] + rng.uniform(-2.5, 2.5), ni, "dribble")
    total = len(tl) - 1
    period = rng.uniform(0.55, 0.8) * (1.6 if big else 1.0)
    t = np.arange(total) / ctx.fps
    u = (t / period) % 1.0                      # 0: in the hand at the top, 0.5: on the floor
    hand_y = rng.uniform(0.05, 0.2) + (0.1 if big else 0.0)   # top of the ball, relative to the root
    side = 0.0 if big else -0.28                # the right hand dribbles: body's right is −x
    ahead = 0.2 + radius + (0.1 if big else 0.0)
    script = ObjectScript(grip=ctx.grip([(0.0, radius + 0.05, 0.0)] * 2, hands=(big, True),
                                         normals=[(0.0, -1.0, 0.0)] * 2, standoff=BAR_STANDOFF) if not big else
                          ctx.grip([(radius + 0.1, 0.0, 0.0), (-radius - 0.1, 0.0, 0.0)]))
    for i in range(total):
        script.mode.append(("ball", u[i], hand_y, side, ahead))
        w = float(np.clip(1.5 - np.abs((u[i] + 0.5) % 1.0 - 0.5) / 0.1, 0, 1))  # near the top of the bounce
        script.grip_weight.append([w if big else 0.0, w])
    return Plan(tl, script)


def drag_by_handle(ctx: Context) -> Plan:
    """Take the handle with the right hand, tip the object onto its back edge, pull it along."""
    rng = ctx.rng
    v = ctx.template.vertices
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    top = v[:, 1].max()
    handle = _top_handle_grip(ctx)
    stand = _approach_point(obj_xz, psi_o, 0.5 * ctx.extent[2] + 0.3)
    tl = _start(ctx, stand, psi_o)
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.2, 1.2, 4, 1.2, 2]) * 0.98]
    script = ObjectScript(grip=handle)
    floor0 = ctx.floor_pose(obj_xz, psi_o)
    tl.walk(stand, n[0], "approach", face=psi_o)
    _extend(script, tl.segment, floor0, (0, 0))
    tl.hold(n[1], "grasp", crouch=float(np.clip(0.75 - top, 0, 0.5)), reach=0.6)
    _extend(script, tl.segment, floor0, _ramp_weight(True, (False, True)))
    # Tipped back by 35–50° about the template x axis, behind and to the right of the body.
    tip = Rotation.from_euler("x", -rng.uniform(0.6, 0.85)).as_matrix()
    drag = ("push", yaw_matrix(np.pi) @ tip, np.array([-0.22, 0.0, -0.25 - 0.5 * ctx.extent[2]]))
    tl.hold(max(n[2], int(ctx.fps)), "tip", crouch=0.0)  # a half turn and a tip: a second at least
    script.mode += [("blend", floor0, drag, w) for w in np.linspace(0, 1, tl.segment)]
    script.grip_weight += [[0, 1]] * tl.segment
    tl.walk(_away_point(ctx, tl.last[0], tl.last[1] + np.pi, (1.2, 2.2)), n[3], "drag")
    _extend(script, tl.segment, drag, (0, 1))
    tl.hold(n[4], "release", reach=0.0)
    _extend(script, tl.segment, ("placed",), _ramp_weight(False, (False, True)))
    tl.walk(_away_point(ctx, tl.last[0], tl.last[1]), n[5], "leave")
    _extend(script, tl.segment, ("placed",), (0, 0))
    return Plan(tl, script)


def carry_by_handle(ctx: Context) -> Plan:
    """Pick up by the top handle with one hand, carry it at the side, lift it to the chest, set it down."""
    rng = ctx.rng
    v = ctx.template.vertices
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    top = v[:, 1].max()
    grip = _top_handle_grip(ctx)
    # Stand with the object by the right foot, so that it comes up beside the leg.
    left = np.array([np.cos(psi_o), -np.sin(psi_o)])
    stand = _approach_point(obj_xz, psi_o, 0.1) + (0.3 + 0.5 * ctx.extent[2]) * left
    tl = _start(ctx, stand, psi_o)
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.2, 1.2, 4, 1.2, 1, 2]) * 0.98]
    floor0 = ctx.floor_pose(obj_xz, psi_o + np.pi / 2)   # turned like it will hang
    low = float(np.clip(1.35 - 1.2 * np.ptp(v[:, 1]), 0.35, 1.2))  # the handle's height above the floor
    # Hanging at the right side: the handle near the hanging hand, the object clear of the leg.
    side = ("carry", yaw_matrix(np.pi / 2), np.array([-0.3 - 0.5 * ctx.extent[2], -0.2 - top, 0.1]))
    return _carry_phases(ctx, tl, ObjectScript(grip=grip), n, stand, psi_o, floor0, low, grip.hands,
                         lambda: side, (1.2, 2.4), grasp_reach=0.3, hanging=True)


def carry_long(ctx: Context) -> Plan:
    """A long object (a rolled mat, a long box) lying across the body, hands under it near its ends."""
    rng = ctx.rng
    v = ctx.template.vertices
    psi_o = rng.uniform(-np.pi, np.pi)
    obj_xz = rng.uniform(-0.3, 0.3, 2)
    x = 0.55 * np.abs(v[:, 0]).max()
    under = v[:, 1].min() - 0.05
    grip = ctx.grip([(x, under, 0.0), (-x, under, 0.0)])
    stand = _approach_point(obj_xz, psi_o, 0.5 * ctx.extent[2] + 0.3)
    tl = _start(ctx, stand, psi_o)
    n = [ctx.seconds(f) for f in rng.dirichlet([3, 1.3, 1.3, 4, 1.3, 1, 2]) * 0.98]
    return _carry_phases(ctx, tl, ObjectScript(grip=grip), n, stand, psi_o, ctx.floor_pose(obj_xz, psi_o), 0.85,
                         (True, True), lambda: _carry_offset(ctx, rng.uniform(-0.05, 0.15), extra=0.05), (1.0, 2.2))


PROGRAMS: dict[str, Program] = {p.name: p for p in (
    Program("lift_and_carry", ("boxlarge", "boxmedium", "boxsmall", "boxtiny", "toolbox", "plasticcontainer",
                               "monitor", "keyboard", "suitcase", "backpack", "trashbin"), lift_and_carry),
    Program("push_and_pull", ("tablesmall", "tablesquare", "chairwood", "chairblack", "trashbin", "boxlarge",
                              "stool", "plasticcontainer"), push_and_pull),
    Program("sit_and_stand", ("chairwood", "chairblack", "stool", "yogaball", "boxlarge"), sit_and_stand),
    Program("hold_and_turn", ("monitor", "keyboard", "boxmedium", "boxsmall", "boxtiny", "basketball",
                              "plasticcontainer", "toolbox", "boxlong", "backpack"), hold_and_turn),
    Program("bounce_ball", ("basketball", "yogaball"), bounce_ball),
    Program("drag_by_handle", ("suitcase",), drag_by_handle),
    Program("carry_by_handle", ("suitcase", "toolbox", "backpack"), carry_by_handle),
    Program("carry_long", ("yogamat", "boxlong"), carry_long),
)}


def programs_for(category: str) -> list[str]:
    """Names of the programs that suit an object category (all of them for a user mesh)."""
    names = [p.name for p in PROGRAMS.values() if category in p.categories]
    return names or ["hold_and_turn", "lift_and_carry"]
