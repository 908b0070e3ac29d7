"""Procedural whole-body motion in the world frame (y up, floor at y = 0, metres, seconds).

A body's world pose is its root position, its heading ψ (rotation about +y; the body faces
(sin ψ, 0, cos ψ)) and its joint rotations. Joint rotations are axis-angles in Anny's rest
axes (x to the body's left, y to its back, z up), which compose down the chain: a hip
flexes forward about −x, a knee about +x, the spine bends forward about +x.

Timelines are built from segments (walk, turn, hold, crouch, sit) that each fill a number
of frames; the pose of each frame is a sum of posture layers (gait, crouch, sit, style).
A segment asked for fewer frames than a person needs for it is stretched to human speeds
(``WALK_SPEED``, ``TURN_RATE``, ``POSTURE_RATE``), so programs read a segment's length
back from ``Timeline.segment``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vistracker_ros.body.layouts import MAIN_JOINTS

__all__ = ["Timeline", "ease", "heading_of", "yaw_matrix"]

_J = {name: i for i, name in enumerate(MAIN_JOINTS)}

# Human limits, as segment averages (``ease`` peaks at 1.5 times the average):
WALK_SPEED = 1.2      # m/s, so at most 1.8 m/s
TURN_RATE = 2.5       # rad/s, so at most 215°/s
POSTURE_RATE = 1.2    # crouch, sit and reach units per second


def ease(s: np.ndarray) -> np.ndarray:
    """Smoothstep on [0, 1]: zero velocity at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def yaw_matrix(psi) -> np.ndarray:
    """(..., 3, 3) rotations about +y by ψ radians."""
    psi = np.asarray(psi, np.float64)
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros(psi.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 1, 1], out[..., 2, 0], out[..., 2, 2] = c, s, 1, -s, c
    return out


def heading_of(direction_xz: np.ndarray) -> float:
    """The ψ that faces along a floor direction (dx, dz)."""
    return float(np.arctan2(direction_xz[0], direction_xz[1]))


def _unwrap_to(psi_from: float, psi_to: float) -> float:
    return psi_from + (psi_to - psi_from + np.pi) % (2 * np.pi) - np.pi


@dataclass
class Timeline:
    """A body's world motion, grown segment by segment.

    Per frame: root_xz (2,), heading ψ, gait phase and amplitude, crouch c ∈ [0, 1],
    sit s ∈ [0, 1], arm reach r ∈ [0, 1] (arms forward, the IK's starting posture), and a
    phase label.
    """

    fps: float
    rng: np.random.Generator
    stride: float = 1.3          # metres per gait cycle
    arm_swing: float = 0.35
    root_xz: list = field(default_factory=list)
    heading: list = field(default_factory=list)
    gait: list = field(default_factory=list)
    gait_amp: list = field(default_factory=list)
    crouch: list = field(default_factory=list)
    sit: list = field(default_factory=list)
    reach: list = field(default_factory=list)
    phase: list = field(default_factory=list)
    segment: int = 0             # frames the last segment added

    def __len__(self) -> int:
        return len(self.phase)

    @property
    def last(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.root_xz[-1]), float(self.heading[-1])

    def start(self, xz, psi: float) -> "Timeline":
        self._push(np.asarray(xz, float), psi, 0.0, 0.0, 0.0, 0.0, 0.0, "start")
        return self

    def _push(self, xz, psi, gait, amp, crouch, sit, reach, phase) -> None:
        self.root_xz.append(np.asarray(xz, float))
        self.heading.append(float(psi))
        self.gait.append(float(gait))
        self.gait_amp.append(float(amp))
        self.crouch.append(float(crouch))
        self.sit.append(float(sit))
        self.reach.append(float(reach))
        self.phase.append(phase)

    def _state(self):
        return (self.gait[-1], self.crouch[-1], self.sit[-1], self.reach[-1])

    def _frames(self, frames: int, seconds: float) -> int:
        """The frames a segment gets: as asked, or as many as it takes at human speed."""
        self.segment = max(int(frames), int(np.ceil(seconds * self.fps - 1e-9)), 1)
        return self.segment

    def walk(self, to_xz, frames: int, phase: str, reach=None, backwards: bool = False,
             face=None) -> "Timeline":
        """Walk to a floor point, turning towards it first; ``face`` overrides the heading at the end."""
        xz0, psi0 = self.last
        gait0, crouch, sit, reach0 = self._state()
        to_xz = np.asarray(to_xz, float)
        d = to_xz - xz0
        dist = float(np.linalg.norm(d))
        psi_walk = psi0 if dist < 1e-6 else heading_of(-d if backwards else d)
        psi_walk = _unwrap_to(psi0, psi_walk)
        psi_end = psi_walk if face is None else _unwrap_to(psi_walk, face)
        reach1 = reach0 if reach is None else reach
        turn_in, turn_out = abs(psi_walk - psi0) / TURN_RATE, abs(psi_end - psi_walk) / TURN_RATE
        # Turning takes at most half the segment, at the start and at the end.
        frames = self._frames(frames, max(dist / WALK_SPEED, 2 * (turn_in + turn_out),
                                          abs(reach1 - reach0) / POSTURE_RATE))
        seconds = frames / self.fps
        f_in = min(0.5, max(0.25, turn_in / seconds))
        f_out = min(0.5, max(0.25, turn_out / seconds))
        for i in range(1, frames + 1):
            s = i / frames
            psi = (psi0 + (psi_walk - psi0) * ease(s / f_in)
                   + (psi_end - psi_walk) * ease((s - 1 + f_out) / f_out))
            travelled = dist * ease(s)
            gait = gait0 + (-1 if backwards else 1) * travelled / self.stride
            amp = min(1.0, 4 * min(s, 1 - s) + 0.2) if dist > 0.05 else 0.3 * np.sin(np.pi * s)
            self._push(xz0 + d * ease(s), psi, gait, amp, crouch, sit, reach0 + (reach1 - reach0) * ease(s), phase)
        return self

    def turn(self, psi_to: float, frames: int, phase: str) -> "Timeline":
        """Turn on the spot, stepping."""
        xz, psi0 = self.last
        gait0, crouch, sit, reach = self._state()
        psi_to = _unwrap_to(psi0, psi_to)
        frames = self._frames(frames, abs(psi_to - psi0) / TURN_RATE)
        for i in range(1, frames + 1):
            s = i / frames
            steps = abs(psi_to - psi0) / np.pi  # about two steps per half turn
            self._push(xz, psi0 + (psi_to - psi0) * ease(s), gait0 + steps * ease(s), 0.35 * np.sin(np.pi * s),
                       crouch, sit, reach, phase)
        return self

    def hold(self, frames: int, phase: str, crouch=None, sit=None, reach=None, sway: float = 0.0,
             to_xz=None) -> "Timeline":
        """Stay (or shift to ``to_xz``) while blending crouch, sit and reach to new values."""
        xz, psi = self.last
        gait, c0, s0, r0 = self._state()
        c1 = c0 if crouch is None else crouch
        s1 = s0 if sit is None else sit
        r1 = r0 if reach is None else reach
        xz1 = xz if to_xz is None else np.asarray(to_xz, float)
        frames = self._frames(frames, max(np.linalg.norm(xz1 - xz) / WALK_SPEED,
                                          max(abs(c1 - c0), abs(s1 - s0), abs(r1 - r0)) / POSTURE_RATE,
                                          2 * np.pi * abs(sway) / TURN_RATE))
        for i in range(1, frames + 1):
            e = ease(i / frames)
            self._push(xz + (xz1 - xz) * e, psi + sway * np.sin(2 * np.pi * i / max(frames, 1)), gait, 0.0,
                       c0 + (c1 - c0) * e, s0 + (s1 - s0) * e, r0 + (r1 - r0) * e, phase)
        return self

    def fit(self, frames: int) -> None:
        """Drop the seed frame, then cut or pad by standing still to exactly ``frames`` frames."""
        keys = ("root_xz", "heading", "gait", "gait_amp", "crouch", "sit", "reach", "phase")
        for key in keys:
            setattr(self, key, getattr(self, key)[1:frames + 1])
        while len(self) < frames:
            for key in keys:
                getattr(self, key).append(0.0 if key == "gait_amp" else getattr(self, key)[-1])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in
                ("root_xz", "heading", "gait", "gait_amp", "crouch", "sit", "reach")}

    def joint_rotations(self, style: np.ndarray) -> np.ndarray:
        """(T, J, 3) axis-angles from the posture layers; ``style`` (4,) scales gait, arms, lean, knee."""
        a = self.arrays()
        t = len(self)
        pose = np.zeros((t, len(MAIN_JOINTS), 3))
        phi = 2 * np.pi * a["gait"]
        amp = a["gait_amp"] * style[0]
        crouch, sit, reach = a["crouch"], a["sit"], a["reach"]
        for side, sign in (("left", 1.0), ("right", -1.0)):
            swing = amp * np.sin(phi + (0 if side == "left" else np.pi))
            knee = amp * np.maximum(0.0, np.sin(phi + (0 if side == "left" else np.pi) + 1.2))
            # Crouch: the pelvis pitches forward (see pelvis_pitch), thighs forward, shins
            # forward, feet flat; sit: thighs level, shins vertical.
            pose[:, _J[f"{side}_hip"], 0] = -0.45 * swing - 1.3 * crouch - 1.55 * sit
            pose[:, _J[f"{side}_knee"], 0] = 0.75 * knee * style[3] + 1.3 * crouch + 1.6 * sit
            pose[:, _J[f"{side}_ankle"], 0] = 0.15 * swing - 0.6 * crouch
            # Arms: down at the sides (Anny's rest is an A-pose), swinging against the legs;
            # reach brings them forward with the elbows bent, where the IK starts from.
            arm_down = sign * (0.58 - 0.05 * style[1])
            pose[:, _J[f"{side}_shoulder"], 1] = arm_down * (1 - 0.3 * reach)
            pose[:, _J[f"{side}_shoulder"], 0] = 0.4 * style[1] * swing * (1 - reach) - 0.9 * reach
            pose[:, _J[f"{side}_elbow"], 0] = -0.25 - 0.15 * np.abs(swing) - 0.7 * reach
            pose[:, _J[f"{side}_elbow"], 2] = -sign * 0.2 * reach
        pose[:, _J["spine1"], 0] = 0.35 * crouch + 0.1 * sit
        pose[:, _J["spine2"], 0] = 0.25 * crouch
        pose[:, _J["spine2"], 2] = 0.06 * amp * np.sin(phi)   # counter-rotation of the trunk
        pose[:, _J["head"], 0] = -0.3 * crouch
        return pose

    def pelvis_pitch(self, style: np.ndarray) -> np.ndarray:
        """(T,) forward tilt of the pelvis (about the body's left axis), radians."""
        a = self.arrays()
        return 0.04 * style[2] + 0.06 * a["gait_amp"] + 0.6 * a["crouch"]
