"""Object rotation under occlusion: HVOP-Net and the paper's baselines behind one interface.

Every method takes an ``ObjectTrack`` (body poses, per-frame object rotations, visibility)
and returns (T, 3, 3) rotations. Frames with visibility below ``threshold`` (δ = 0.5 in
the paper) are the occluded ones. Translation is not predicted by any of them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from vistracker_ros.errors import HvopError
from vistracker_ros.geometry.rotations import from_rot6d, rot6d
from vistracker_ros.hvop.model import HVOPNet
from vistracker_ros.hvop.sequences import PoseSequence, body_features
from vistracker_ros.objects.symmetry import Symmetry
from vistracker_ros.smoothnet import SmoothNet, smooth_rotations

__all__ = ["ObjectTrack", "Infiller", "RawInput", "SlerpInfill", "HeadingSlerpInfill", "heading_fill", "heading_frames", "SmoothNetInfill", "HVOPInfill", "OCCLUDED_BELOW"]

OCCLUDED_BELOW = 0.5


@dataclass
class ObjectTrack:
    """body_rot (T, J+1, 3, 3), body_transl (T, 3) m, object_rot (T, 3, 3), visibility (T,);
    symmetry: the template's, whose members the infillers do not tell apart."""

    body_rot: np.ndarray
    body_transl: np.ndarray
    object_rot: np.ndarray
    visibility: np.ndarray
    symmetry: Symmetry = field(default_factory=Symmetry.none)

    def __len__(self) -> int:
        return len(self.object_rot)

    @staticmethod
    def of(seq: PoseSequence, object_rot: np.ndarray, symmetry: Symmetry | None = None) -> "ObjectTrack":
        """The sequence's body and visibility with the given (predicted) object rotations."""
        return ObjectTrack(seq.body_rot, seq.body_transl, np.asarray(object_rot, float), seq.visibility,
                           symmetry or Symmetry.none())


class Infiller:
    """Base: ``__call__(track) -> (T, 3, 3)``."""

    name = "base"

    def __init__(self, threshold: float = OCCLUDED_BELOW) -> None:
        self.threshold = threshold

    def visible(self, track: ObjectTrack) -> np.ndarray:
        return np.asarray(track.visibility) >= self.threshold

    def rotations(self, track: ObjectTrack) -> np.ndarray:
        """The track's rotations as one continuous motion within the template's symmetry class,
        carried on by the visible frames (``Symmetry.continuous``): what every filter reads."""
        return track.symmetry.continuous(track.object_rot, self.visible(track))

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        raise NotImplementedError


class RawInput(Infiller):
    """The per-frame predictions as they are."""

    name = "raw"

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        return np.asarray(track.object_rot, float).copy()


def slerp_fill(rotations: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Occluded frames by spherical interpolation between the nearest visible frames on either
    side; before the first and after the last visible frame, the nearest visible rotation."""
    out = np.asarray(rotations, float).copy()
    idx = np.flatnonzero(visible)
    if len(idx) == 0:
        return out
    times = np.arange(len(out))
    inner = (times > idx[0]) & (times < idx[-1]) & ~visible
    if len(idx) > 1 and inner.any():
        out[inner] = Slerp(idx, Rotation.from_matrix(out[idx]))(times[inner]).as_matrix()
    out[: idx[0]] = out[idx[0]]
    out[idx[-1] + 1:] = out[idx[-1]]
    return out


def heading_frames(root: np.ndarray) -> np.ndarray:
    """The body's heading, (T, 3, 3) root rotations → (T, 3, 3) frames with columns (right, up,
    forward): up is the clip's mean body up axis (the root's y column; the camera's pitch and
    roll stay out), forward the root's z axis made level. The frame turns with the person
    about the vertical and not when they bend: a carried object turns with them, and keeps
    upright while they lift it."""
    root = np.asarray(root, float)
    up = root[:, :, 1].mean(0)
    up /= np.linalg.norm(up)
    forward = root[:, :, 2] - np.outer(root[:, :, 2] @ up, up)
    level = np.linalg.norm(forward, axis=1)
    # Facing straight up or down (lying): the right axis made level stands in for it.
    right = root[:, :, 0] - np.outer(root[:, :, 0] @ up, up)
    forward = np.where(level[:, None] > 1e-3, forward, np.cross(right, up))
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    return np.stack([np.cross(up, forward), np.broadcast_to(up, forward.shape), forward], -1)


def heading_fill(rotations: np.ndarray, root: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """``slerp_fill`` of the object's rotation relative to the body's heading (``heading_frames``),
    turned back into the camera frame: a held object that turns with the person stays held
    through a gap, and one that stays upright while they bend keeps upright."""
    frames = heading_frames(root)
    rel = np.transpose(frames, (0, 2, 1)) @ np.asarray(rotations, float)
    return frames @ slerp_fill(rel, visible)


class SlerpInfill(Infiller):
    """The paper's interpolation baseline."""

    name = "slerp"

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        return slerp_fill(self.rotations(track), self.visible(track))


class HeadingSlerpInfill(Infiller):
    """SLERP relative to the body's heading (``heading_fill``): the base HVOP-Net corrects."""

    name = "slerp_heading"

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        return heading_fill(self.rotations(track), track.body_rot[:, 0], self.visible(track))


class SmoothNetInfill(Infiller):
    """SmoothNet over the object rotation (6D), every frame."""

    name = "smoothnet"

    def __init__(self, net: SmoothNet, threshold: float = OCCLUDED_BELOW) -> None:
        super().__init__(threshold)
        self.net = net

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        return smooth_rotations(self.net, self.rotations(track))


class HVOPInfill(Infiller):
    """HVOP-Net over a sequence of any length, autoregressively.

    Clips of ``clip`` frames start every ``stride`` frames; the first ``stride`` frames of
    each clip after the first are the previous clips' outputs, marked visible, and each
    clip commits the ``stride`` frames after them (the last clip commits to the end). The
    input rotations are first made one continuous motion within the template's symmetry class
    and smoothed by ``smoother`` (the paper's choice) when given.
    Visible frames keep their (smoothed) input; occluded ones take the network's rotation.
    """

    name = "hvop"

    def __init__(self, net: HVOPNet, smoother: SmoothNet | None = None, clip: int = 180, stride: int = 30,
                 threshold: float = OCCLUDED_BELOW) -> None:
        super().__init__(threshold)
        if not 0 < stride < clip:
            raise HvopError(f"HVOP-Net stride {stride} must lie between 0 and the clip length {clip}")
        self.net, self.smoother, self.clip, self.stride = net.eval(), smoother, clip, stride

    def prepare(self, object_rot: np.ndarray, symmetry: Symmetry | None = None,
                visible: np.ndarray | None = None, start: np.ndarray | None = None) -> np.ndarray:
        """(T, 3, 3) input rotations → (T, 6) network input: continuous within the symmetry class,
        carried on by the visible (T,) frames from ``start`` (``Symmetry.continuous``), then
        smoothed when a smoother is set."""
        rot = np.asarray(object_rot, float)
        if symmetry is not None:
            rot = symmetry.continuous(rot, visible, start)
        if self.smoother is not None:
            rot = smooth_rotations(self.smoother, rot)
        return rot6d(rot).astype(np.float32)

    @torch.no_grad()
    def clip_rotations(self, body_rot: np.ndarray, body_transl: np.ndarray, six: np.ndarray,
                       visible: np.ndarray) -> np.ndarray:
        """One clip (at most ``clip`` frames) through the network: (L, 6) in → (L, 6) out, where
        visible frames keep their input and occluded ones take the prediction."""
        body = body_features(body_rot, body_transl)[None]
        base = heading_fill(from_rot6d(torch.from_numpy(six)).numpy(), body_rot[:, 0], visible)
        pred = self.net(body, torch.from_numpy(six)[None], torch.from_numpy(visible)[None],
                        torch.as_tensor(base, dtype=torch.float32)[None])[0]
        return np.where(visible[:, None], six, rot6d(from_rot6d(pred).numpy()))

    def __call__(self, track: ObjectTrack) -> np.ndarray:
        t = len(track)
        visible = self.visible(track)
        six_in = self.prepare(track.object_rot, track.symmetry, visible)
        out = np.zeros_like(six_in)
        start, prefix = 0, self.stride
        while True:
            end = min(start + self.clip, t)
            obj = six_in[start:end].copy()
            vis = visible[start:end].copy()
            if start > 0:
                obj[:prefix], vis[:prefix] = out[start:start + prefix], True
            pred = self.clip_rotations(track.body_rot[start:end], track.body_transl[start:end], obj, vis)
            lo = 0 if start == 0 else prefix
            hi = end - start if end == t else prefix + self.stride
            out[start + lo:start + hi] = pred[lo:hi]
            if end == t:
                break
            start += self.stride
        return from_rot6d(torch.from_numpy(out)).numpy().astype(np.float64)
