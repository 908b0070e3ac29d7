"""Pose sequences for HVOP-Net: body and object poses of a whole sequence as arrays."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import roma
import torch

from vistracker_ros.errors import HvopError
from vistracker_ros.geometry.rotations import rot6d
from vistracker_ros.results import Results, load_results

__all__ = ["PoseSequence", "body_features", "body_rotations", "load_split"]


@dataclass
class PoseSequence:
    """One sequence in the camera frame.

    body_rot (T, J+1, 3, 3): global orientation then the J joint rotations; body_transl (T, 3) m;
    object_rot (T, 3, 3) and object_transl (T, 3) map template to camera; visibility (T,) in [0, 1].
    """

    name: str
    category: str
    body_rot: np.ndarray
    body_transl: np.ndarray
    object_rot: np.ndarray
    object_transl: np.ndarray
    visibility: np.ndarray
    stamps_ns: np.ndarray

    def __len__(self) -> int:
        return len(self.body_rot)

    @staticmethod
    def from_results(results: Results, name: str = "") -> "PoseSequence":
        """Frames with a body and an object pose; visibility missing → 1 (assumed visible)."""
        frames = [f for f in results.frames if f.valid and f.body is not None and f.object_rotation is not None]
        if not frames:
            raise HvopError(f"{name or 'results'}: no frame has both a body and an object pose")
        body = results.stacked_body(frames)
        rot = body_rotations(body)
        vis = np.array([1.0 if f.object_visibility is None else f.object_visibility for f in frames])
        return PoseSequence(
            name=name, category=results.object_category or "",
            body_rot=rot.astype(np.float32), body_transl=body["transl"].astype(np.float32),
            object_rot=np.stack([f.object_rotation for f in frames]).astype(np.float64),
            object_transl=np.stack([f.object_translation for f in frames]).astype(np.float64),
            visibility=vis.astype(np.float32), stamps_ns=np.array([f.stamp_ns for f in frames], np.int64))


def body_rotations(body: dict[str, np.ndarray]) -> np.ndarray:
    """T bodies (BodyParams arrays) → (T, J+1, 3, 3) float64: the root's rotation, then the joints'."""
    aa = np.concatenate([body["global_orient"][:, None], body["body_pose"]], axis=1)
    return roma.rotvec_to_rotmat(torch.from_numpy(aa.astype(np.float64))).numpy()


def body_features(body_rot: np.ndarray | torch.Tensor, body_transl: np.ndarray | torch.Tensor) -> torch.Tensor:
    """HVOP-Net's body input: (..., T, J+1, 3, 3) and (..., T, 3) → (..., T, (J+1)·6 + 3).

    Rotations in 6D; translation relative to the clip's first frame, so a clip's features
    do not depend on where in the room it happens.
    """
    rot = torch.as_tensor(body_rot, dtype=torch.float32)
    transl = torch.as_tensor(body_transl, dtype=torch.float32)
    six = rot[..., :, :2].reshape(*rot.shape[:-3], -1)
    return torch.cat([six, transl - transl[..., :1, :]], dim=-1)


def load_split(folder: str | Path) -> list[PoseSequence]:
    """Every ``*/gt.json`` sequence of a split folder, sorted by folder name."""
    files = sorted(Path(folder).glob("*/gt.json"))
    if not files:
        raise FileNotFoundError(f"{folder}: no sequence folders with gt.json")
    return [PoseSequence.from_results(load_results(f), f.parent.name) for f in files]
