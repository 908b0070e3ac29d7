"""Rotational symmetries of object templates, and the symmetry-aware rotation error."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Symmetry", "rotation_angle_deg"]


def _normal(a: np.ndarray) -> np.ndarray:
    """A unit vector normal to a (3,)."""
    n = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    return n / np.linalg.norm(n)


def rotation_angle_deg(r_gt: np.ndarray, r_pred: np.ndarray) -> np.ndarray:
    """Geodesic angle θ = arccos((tr(R_gt R_predᵀ) − 1) / 2) in degrees; (..., 3, 3) → (...).

    Computed as 2·arcsin(‖R_gt − R_pred‖_F / 2√2), the same angle, because arccos near 1
    turns rounding in stored matrices into spurious hundredths of a degree.
    """
    diff = np.linalg.norm(np.asarray(r_gt, float) - np.asarray(r_pred, float), axis=(-2, -1))
    return np.degrees(2.0 * np.arcsin(np.clip(diff / (2.0 * np.sqrt(2.0)), 0.0, 1.0)))


@dataclass(frozen=True)
class Symmetry:
    """The rotations g with g·template = template.

    kind:
        ``none``: only the identity.
        ``discrete``: a finite group given by ``rotations`` (G, 3, 3), identity included.
        ``axial``: every rotation about ``axis``; with ``flip`` also the half turns that
        reverse it (a closed cylinder).
        ``spherical``: every rotation (a ball).
    """

    kind: Literal["none", "discrete", "axial", "spherical"]
    rotations: np.ndarray = field(default_factory=lambda: np.eye(3)[None])
    axis: tuple[float, float, float] | None = None
    flip: bool = False

    @staticmethod
    def none() -> "Symmetry":
        return Symmetry("none")

    @staticmethod
    def spherical() -> "Symmetry":
        return Symmetry("spherical")

    @staticmethod
    def axial(axis, flip: bool) -> "Symmetry":
        a = np.asarray(axis, float)
        return Symmetry("axial", axis=tuple(a / np.linalg.norm(a)), flip=flip)

    @staticmethod
    def cyclic(n: int, axis) -> "Symmetry":
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        rots = Rotation.from_rotvec(np.outer(2 * np.pi * np.arange(n) / n, a)).as_matrix()
        return Symmetry("discrete", rotations=rots)

    @staticmethod
    def box() -> "Symmetry":
        """A box with three different side lengths: identity and the half turns about x, y, z."""
        rots = np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
        return Symmetry("discrete", rotations=rots)

    def error_deg(self, r_gt: np.ndarray, r_pred: np.ndarray) -> np.ndarray:
        """Smallest rotation angle between R_gt and R_pred·g over the symmetries g; (N,3,3) → (N,)."""
        r_gt = np.asarray(r_gt, float)
        r_pred = np.asarray(r_pred, float)
        if self.kind == "spherical":
            return np.zeros(r_gt.shape[:-2])
        if self.kind == "axial":
            # Rotations about the axis are free, so only where the axis points matters.
            a = np.asarray(self.axis)
            u, v = r_gt @ a, r_pred @ a
            cos = np.einsum("...i,...i->...", u, v)
            if self.flip:
                cos = np.abs(cos)
            return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), cos))
        errors = [rotation_angle_deg(r_gt, r_pred @ g) for g in self.rotations]
        return np.min(np.stack(errors), axis=0)

    def equivalents(self, count: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """How the rotation losses treat the symmetry: rotations G (count, 3, 3) and a weight M
        (3, 3) such that min_g ‖(R_pred − R_gt·g)·M‖² is zero exactly for the equivalent poses.

        none / discrete: G the group (padded with the identity), M = I; axial: only where the
        axis a points counts, M = a·aᵀ (with ``flip`` also a half turn that reverses a);
        spherical: M = 0."""
        g = np.repeat(np.eye(3)[None], count, 0)
        m = np.eye(3)
        if self.kind == "discrete":
            rots = np.asarray(self.rotations)[:count]
            g[:len(rots)] = rots
        elif self.kind == "axial":
            a = np.asarray(self.axis, float)
            m = np.outer(a, a)
            if self.flip:
                g[1] = Rotation.from_rotvec(np.pi * _normal(a)).as_matrix()
        elif self.kind == "spherical":
            m = np.zeros((3, 3))
        return g.astype(np.float32), m.astype(np.float32)

    def nearest(self, rotations: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Each of the rotations (N, 3, 3) replaced by the member of its class nearest
        ``reference`` ((N, 3, 3) or (3, 3)) in the Frobenius norm. Discrete: the R·g nearest;
        a ball: the reference itself; an axis a: the members of R are the X with X·a = R·a
        (or −R·a with ``flip``), and the one nearest P is S·P, S the least rotation taking
        P·a to R·a."""
        r = np.asarray(rotations, float)
        ref = np.broadcast_to(np.asarray(reference, float), r.shape)
        if self.kind == "none":
            return r.copy()
        if self.kind == "spherical":
            return ref.copy()
        if self.kind == "discrete":
            members = r[:, None] @ np.asarray(self.rotations)[None]                 # (N, G, 3, 3)
            best = np.linalg.norm(members - ref[:, None], axis=(-2, -1)).argmin(1)
            return members[np.arange(len(r)), best]
        a = np.asarray(self.axis)
        u, v = ref @ a, r @ a
        cos = np.einsum("ni,ni->n", u, v)
        if self.flip:
            v = np.where(cos[:, None] < 0, -v, v)
            cos = np.abs(cos)
        cross = np.cross(u, v)
        sin = np.linalg.norm(cross, axis=1)
        axis = cross / np.maximum(sin, 1e-12)[:, None]
        for i in np.flatnonzero(sin <= 1e-9):   # no turn, or a half turn: about any normal
            axis[i] = _normal(u[i])
        return Rotation.from_rotvec(axis * np.arctan2(sin, cos)[:, None]).as_matrix() @ ref

    def continuous(self, rotations: np.ndarray, trusted: np.ndarray | None = None,
                   start: np.ndarray | None = None) -> np.ndarray:
        """(T, 3, 3) rotations of a track → the same poses, each frame's member of its class chosen
        nearest the last trusted frame's before it (the first's nearest ``start``, (3, 3),
        default the identity: a window that continues a track starts from its last pose): a
        symmetric template's per-frame predictions may answer any member, and a temporal filter
        over them must see one continuous motion. trusted (T,) bool, default all: frames that
        carry the chain on (an occluded frame's rotation may be plainly wrong, and the member
        after it would be chosen against it). A ball's track becomes ``start``."""
        r = np.asarray(rotations, float)
        if self.kind == "none" or len(r) == 0:
            return r.copy()
        trusted = np.ones(len(r), bool) if trusted is None else np.asarray(trusted, bool)
        out = np.empty_like(r)
        ref = np.eye(3) if start is None else np.asarray(start, float)
        for i in range(len(r)):
            out[i] = self.nearest(r[i:i + 1], ref)[0]
            if trusted[i]:
                ref = out[i]
        return out

    def to_dict(self) -> dict:
        out: dict = {"kind": self.kind}
        if self.kind == "discrete":
            out["rotations"] = np.round(self.rotations, 9).tolist()
        if self.kind == "axial":
            out["axis"] = list(self.axis)
            out["flip"] = self.flip
        return out
