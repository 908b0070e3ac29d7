"""Hand inverse kinematics on the Anny skeleton: put the palms on contact points.

Damped least squares with the geometric Jacobian (a rotation δ about a joint's head moves
a distal point p by δ × (p − head)), solved for a whole batch of frames at once. No
library here solves IK on Anny's 104-bone rig, and autograd Jacobians would cost one
backward pass per residual, so the Jacobian is written out.

Anny's ``local-ref`` pose parameter P_k of a bone composes with its parent's world delta
as D_k = D_parent · P_k, so a world rotation δ at bone k is the parameter update
P_k ← exp(Mᵀ δ) P_k with M = R(G_parent) · R(G⁰_parent)ᵀ, G⁰ the identity-pose bone poses.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np
import roma
import torch

from vistracker_ros.body import BodyParams
from vistracker_ros.body.anny_body import _JOINT_BONES, AnnyBody
from vistracker_ros.body.parts import PART_NAMES

__all__ = ["HandIK", "HandTargets", "SIDES"]

SIDES = ("left", "right")
_CHAIN = ("collar", "shoulder", "elbow", "wrist")
# How freely each chain joint moves (column scale of the Jacobian): the collar barely.
_CHAIN_FREEDOM = {"collar": 0.25, "shoulder": 1.0, "elbow": 1.0, "wrist": 0.8}
# Metres of position error worth one radian of palm-orientation error.
_NORMAL_WEIGHT = 0.12
_MAX_STEP = 0.17
# Clearance probes (elbow head, mid-forearm, wrist head): margin in metres, chain joints that move them.
_CLEARANCE = ((0.05, 2), (0.045, 3), (0.035, 3))


@dataclass
class HandTargets:
    """Where each palm goes, for a batch of B frames (output frame of the body, metres).

    Attributes:
        points: (B, 2, 3) palm-centre targets for (left, right).
        normals: (B, 2, 3) unit directions the palms face (into the object).
        active: (B, 2) bool, which hands to solve.
        clearance: optional map from (B, P, 3) points to their signed distances (B, P) from
            the object and outward normals (B, P, 3), so the arms stay outside it.
    """

    points: np.ndarray
    normals: np.ndarray
    active: np.ndarray
    clearance: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None


@functools.lru_cache(maxsize=None)
def _palm_geometry(model: AnnyBody) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per side: palm-centre vertex index, rest palm normal, and how far the fingers reach in front (m)."""
    bones = list(model.model.bone_labels)
    with torch.no_grad():
        rest = model.model()
    verts = rest["rest_vertices"][0].numpy()
    heads = rest["rest_bone_heads"][0].numpy()
    parts = model.vertex_parts.numpy()
    centre_idx, normals, palms = [], [], []
    for side, s in zip(SIDES, "LR"):
        h = {n: heads[bones.index(f"{n}.{s}")] for n in ("wrist", "finger3-1", "finger2-1", "finger5-1", "finger1-3")}
        centre = 0.4 * h["wrist"] + 0.6 * h["finger3-1"]
        n = np.cross(h["finger3-1"] - h["wrist"], h["finger2-1"] - h["finger5-1"])
        n /= np.linalg.norm(n)
        if np.dot(h["finger1-3"] - centre, n) < 0:  # the thumb tip sits in front of the palm
            n = -n
        hand = np.flatnonzero(parts == PART_NAMES.index(f"{side}_forearm"))
        rel = verts[hand] - centre
        in_plane = np.linalg.norm(rel - np.outer(rel @ n, n), axis=1)
        near = hand[in_plane < 0.03]
        centre_idx.append(near[np.argmax((verts[near] - centre) @ n)])
        # How far the relaxed fingers and thumb reach in front of the palm centre.
        palms.append(float(((verts[hand] - verts[centre_idx[-1]]) @ n).max()))
        normals.append(n)
    return np.array(centre_idx), np.array(normals, np.float32), palms


class HandIK:
    """Solves the arm joints (collar, shoulder, elbow, wrist) of Anny so the palms reach targets."""

    def __init__(self, model: AnnyBody, iterations: int = 10, damping: float = 0.03) -> None:
        if not isinstance(model, AnnyBody):
            raise TypeError("HandIK works on the Anny body model")
        self.model = model
        self.iterations = iterations
        self.damping = damping
        self.palm_vertex, self.rest_normals, reach = _palm_geometry(model)
        # Palm targets sit this far off the surface, so the fingertips touch it but stay out.
        self.standoff = max(reach)
        bones = list(model.model.bone_labels)
        names = model.joint_names
        self._joint_index = {(side, j): names.index(f"{side}_{j}") for side in SIDES for j in _CHAIN}
        self._bone = {key: bones.index(_JOINT_BONES[names[idx]]) for key, idx in self._joint_index.items()}
        self._parent = {key: int(model.model.bone_parents[b]) for key, b in self._bone.items()}
        self._wrist_bone = {side: self._bone[(side, "wrist")] for side in SIDES}

    def palms(self, vertices: torch.Tensor, bone_poses: torch.Tensor, rest_bones: torch.Tensor):
        """Palm centres (B, 2, 3) and palm normals (B, 2, 3) of posed bodies."""
        centres = vertices[:, torch.as_tensor(self.palm_vertex)]
        normals = []
        for k, side in enumerate(SIDES):
            b = self._wrist_bone[side]
            delta = bone_poses[:, b, :3, :3] @ rest_bones[:, b, :3, :3].transpose(1, 2)
            normals.append(delta @ torch.as_tensor(self.rest_normals[k]))
        return centres, torch.stack(normals, 1)

    @torch.no_grad()
    def solve(self, params: BodyParams, targets: HandTargets, iterations: int | None = None) -> tuple[BodyParams, np.ndarray]:
        """New params with the active arms solved, and the residual palm distances (B, 2) in metres."""
        iterations = self.iterations if iterations is None else iterations
        body_pose = params.body_pose.clone()
        rest_bones = self.model.rest_bone_poses(params.shape)
        tp = torch.as_tensor(targets.points, dtype=torch.float32)
        tn = torch.as_tensor(targets.normals, dtype=torch.float32)
        active = torch.as_tensor(targets.active, dtype=torch.bool)
        for it in range(iterations + 1):
            current = BodyParams(params.global_orient, body_pose, params.transl, params.shape)
            vertices, bones = self.model.bone_poses(current)
            centres, normals = self.palms(vertices, bones, rest_bones)
            residual = (tp - centres).norm(dim=-1)
            if it == iterations:
                break
            for k, side in enumerate(SIDES):
                rows = active[:, k]
                if rows.any():
                    self._step(k, side, rows, body_pose, bones, rest_bones, centres, normals, tp, tn, targets.clearance)
        solved = BodyParams(params.global_orient, body_pose, params.transl, params.shape)
        residual = torch.where(active, residual, torch.zeros_like(residual))
        return solved, residual.numpy()

    def _step(self, k, side, rows, body_pose, bones, rest_bones, centres, normals, tp, tn, clearance) -> None:
        """One damped least-squares update of one arm's chain, in place on ``body_pose``."""
        heads = [bones[:, self._bone[(side, j)], :3, 3] for j in _CHAIN]
        # Residuals as (value (B, 3), moving point or None for a direction, weight, joints that move it).
        terms = [(tp[:, k] - centres[:, k], centres[:, k], 1.0, 4),
                 (tn[:, k] - normals[:, k], None, _NORMAL_WEIGHT, 4)]
        if clearance is not None:
            # Keep the elbow, the forearm and the wrist outside the object by a limb's radius.
            probes = torch.stack([heads[2], 0.5 * (heads[2] + heads[3]), heads[3]], 1)
            signed, outward = clearance(probes.numpy())
            for p, (margin, joints) in enumerate(_CLEARANCE):
                push = torch.as_tensor(np.maximum(0.0, margin - signed[:, p]), dtype=torch.float32)
                terms.append((push[:, None] * torch.as_tensor(outward[:, p], dtype=torch.float32), probes[:, p], 1.0, joints))
        err = torch.cat([w * r for r, _, w, _ in terms], -1)
        blocks = []
        for c, j in enumerate(_CHAIN):
            col = []
            for r, point, w, joints in terms:
                if c >= joints:
                    col.append(torch.zeros(r.shape[0], 3, 3))
                elif point is None:
                    col.append(-w * _skew(normals[:, k]))
                else:
                    col.append(-w * _skew(point - heads[c]))
            blocks.append(_CHAIN_FREEDOM[j] * torch.cat(col, 1))
        jac = torch.cat(blocks, 2)  # (B, 3·terms, 12)
        jjt = jac @ jac.transpose(1, 2) + self.damping ** 2 * torch.eye(jac.shape[1])
        step = (jac.transpose(1, 2) @ torch.linalg.solve(jjt, err[..., None]))[..., 0]
        step = torch.where(rows[:, None], step, torch.zeros_like(step))
        for c, j in enumerate(_CHAIN):
            key = (side, j)
            parent = self._parent[key]
            m = bones[:, parent, :3, :3] @ rest_bones[:, parent, :3, :3].transpose(1, 2)
            delta = _CHAIN_FREEDOM[j] * step[:, 3 * c:3 * c + 3]
            # A trust region: linearised steps beyond ~10° overshoot when constraints switch on.
            norm = delta.norm(dim=-1, keepdim=True)
            delta = delta * torch.clamp(_MAX_STEP / norm.clamp_min(1e-9), max=1.0)
            local = (m.transpose(1, 2) @ delta[..., None])[..., 0]
            idx = self._joint_index[key]
            body_pose[:, idx] = roma.rotmat_to_rotvec(roma.rotvec_to_rotmat(local) @ roma.rotvec_to_rotmat(body_pose[:, idx]))


def _skew(v: torch.Tensor) -> torch.Tensor:
    """(B, 3) → (B, 3, 3) with skew(v) @ w = v × w."""
    z = torch.zeros_like(v[:, 0])
    return torch.stack([
        torch.stack([z, -v[:, 2], v[:, 1]], -1),
        torch.stack([v[:, 2], z, -v[:, 0]], -1),
        torch.stack([-v[:, 1], v[:, 0], z], -1),
    ], 1)
