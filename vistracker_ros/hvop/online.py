"""HVOP-Net on a live stream: a sliding window with a fixed lag.

Frames enter one at a time and leave ``lag`` frames later, when the network has seen
that much of what follows. Every ``every`` new frames the last ``window`` frames go
through the network; frames already sent out are fed back as visible inputs, as in the
batch autoregressive scheme, so what was published conditions what comes next.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from vistracker_ros.errors import HvopError
from vistracker_ros.geometry.rotations import from_rot6d
from vistracker_ros.hvop.infill import HVOPInfill
from vistracker_ros.objects.symmetry import Symmetry
from vistracker_ros.runtime.stage import Dropped

__all__ = ["HvopInput", "InfilledFrame", "SlidingInfill"]


@dataclass
class HvopInput:
    """One frame's inputs: body_rot (J+1, 3, 3), the global orientation then the joint
    rotations; body_transl (3,) m; the per-frame object pose, object_rot (3, 3) and
    object_transl (3,) m, template → camera, or None for a frame with no estimate (then it
    counts as occluded whatever ``visibility`` says, and the last pose, carried with the
    body's root, stands in for it); its visibility in [0, 1]."""

    body_rot: np.ndarray
    body_transl: np.ndarray
    object_rot: np.ndarray | None
    object_transl: np.ndarray | None
    visibility: float


@dataclass
class InfilledFrame:
    """One output: rotation (3, 3) and translation (3,) template → camera, the input visibility."""

    stamp_ns: int
    rotation: np.ndarray
    translation: np.ndarray
    visibility: float
    occluded: bool


@dataclass
class _Frame:
    stamp_ns: int
    body_rot: np.ndarray
    body_transl: np.ndarray
    object_rot: np.ndarray
    object_transl: np.ndarray
    visibility: float
    out6: np.ndarray | None = None


class SlidingInfill:
    """HVOP-Net as an online stage (``runtime.OnlineStage``): ``push(stamp, HvopInput)`` → the
    (stamp, InfilledFrame) pairs that are ready; ``flush()`` → all the rest. symmetry: the
    template's (``HVOPInfill.prepare``)."""

    def __init__(self, infill: HVOPInfill, lag: int = 30, every: int = 10, window: int | None = None,
                 symmetry: Symmetry | None = None) -> None:
        self.infill, self.symmetry = infill, symmetry
        self.window = window or infill.clip
        if not 0 <= lag < self.window or every < 1:
            raise HvopError(f"lag {lag} must lie in [0, window {self.window}) and every {every} be ≥ 1")
        self.lag, self.every = lag, every
        self.frames: deque[_Frame] = deque(maxlen=self.window)
        self.pending = 0  # frames at the end of `frames` not yet sent out

    def push(self, stamp_ns: int, inputs: HvopInput) -> list[tuple[int, InfilledFrame]]:
        x = inputs
        rot, transl, vis = x.object_rot, x.object_transl, float(x.visibility)
        if rot is None:
            if not self.frames:
                return [(stamp_ns, Dropped("no object pose yet"))]
            last = self.frames[-1]
            rot, transl, vis = last.object_rot, last.object_transl - last.body_transl + x.body_transl, 0.0
        self.frames.append(_Frame(stamp_ns, np.asarray(x.body_rot, np.float32), np.asarray(x.body_transl, np.float32),
                                  np.asarray(rot, float), np.asarray(transl, float), vis))
        self.pending += 1
        if self.pending < self.lag + self.every:
            return []
        return self._run(self.pending - self.lag)

    def flush(self) -> list[tuple[int, InfilledFrame]]:
        return self._run(self.pending) if self.pending else []

    def _run(self, count: int) -> list[tuple[int, InfilledFrame]]:
        frames = list(self.frames)
        visible = np.array([f.visibility >= self.infill.threshold for f in frames])
        # A symmetric template's chain of class members continues from what was sent out, not
        # from the identity at each window's first frame (that would turn the output by a member).
        start = None if frames[0].out6 is None else from_rot6d(torch.from_numpy(frames[0].out6)).numpy()
        six = self.infill.prepare(np.stack([f.object_rot for f in frames]), self.symmetry, visible, start)
        for k, f in enumerate(frames):
            if f.out6 is not None:
                six[k], visible[k] = f.out6, True
        pred = self.infill.clip_rotations(np.stack([f.body_rot for f in frames]),
                                          np.stack([f.body_transl for f in frames]), six, visible)
        first = len(frames) - self.pending
        out = []
        rots = from_rot6d(torch.from_numpy(pred[first:first + count])).numpy().astype(np.float64)
        for k in range(count):
            f = frames[first + k]
            f.out6 = pred[first + k]
            out.append((f.stamp_ns, InfilledFrame(f.stamp_ns, rots[k], f.object_transl, f.visibility,
                                                  f.visibility < self.infill.threshold)))
        self.pending -= count
        return out
