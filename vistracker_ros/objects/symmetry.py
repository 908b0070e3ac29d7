"""Rotational symmetries of object templates, and the symmetry-aware rotation error."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Symmetry", "rotation_angle_deg"]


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

    def to_dict(self) -> dict:
        out: dict = {"kind": self.kind}
        if self.kind == "discrete":
            out["rotations"] = np.round(self.rotations, 9).tolist()
        if self.kind == "axial":
            out["axis"] = list(self.axis)
            out["flip"] = self.flip
        return out
