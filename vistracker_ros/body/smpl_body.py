"""SMPL / SMPL-H through the ``smplx`` package, for users who hold the model files.

The files cannot ship with this package; point the config's ``body.model_path`` at yours.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from vistracker_ros.body.layouts import BANK
from vistracker_ros.body.model import BodyModel, BodyModelError, BodyOutput, BodyParams
from vistracker_ros.body.parts import PART_NAMES, SMPL_JOINT_PARTS

__all__ = ["SMPLBody"]

# MAIN_JOINTS are SMPL's body joints 1..21 without the feet (10, 11) and hand ends (22, 23).
_SMPL_MAIN = (1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)
# Bank entries that are kinematic joints rather than surface vertices.
_JOINT_KEYPOINTS = {
    "left_shoulder": 16, "right_shoulder": 17, "left_elbow": 18, "right_elbow": 19,
    "left_wrist": 20, "right_wrist": 21, "left_hip": 1, "right_hip": 2,
    "left_knee": 4, "right_knee": 5, "left_ankle": 7, "right_ankle": 8,
}
# Bank entries → keys of smplx's vertex-id tables.
_VERTEX_KEYPOINTS = {
    "nose": "nose", "left_eye": "leye", "right_eye": "reye", "left_ear": "lear", "right_ear": "rear",
    "left_big_toe": "LBigToe", "right_big_toe": "RBigToe", "left_small_toe": "LSmallToe",
    "right_small_toe": "RSmallToe", "left_heel": "LHeel", "right_heel": "RHeel",
    "left_pinky": "lpinky", "right_pinky": "rpinky", "left_index": "lindex", "right_index": "rindex",
    "left_thumb": "lthumb", "right_thumb": "rthumb",
}
# Picked on the rest template next to a landmark (SMPL frame: y up, facing +z).
_OFFSET_KEYPOINTS = {
    "left_eye_inner": ("left_eye", (-0.014, 0.0, 0.0)), "left_eye_outer": ("left_eye", (0.014, 0.0, 0.0)),
    "right_eye_inner": ("right_eye", (0.014, 0.0, 0.0)), "right_eye_outer": ("right_eye", (-0.014, 0.0, 0.0)),
    "mouth_left": ("nose", (0.024, -0.05, 0.0)), "mouth_right": ("nose", (-0.024, -0.05, 0.0)),
}


class SMPLBody(BodyModel):
    """SMPL behind the BodyModel interface.

    Args:
        model_path: a SMPL model file (.pkl) or a folder with ``SMPL_NEUTRAL.pkl``.
        vertex_ids: surface keypoint vertex ids (smplx's keys); default smplx's SMPL-H table.
        num_betas: shape coefficients used.
    """

    name = "smpl"

    def __init__(self, model_path: str | Path, vertex_ids: dict[str, int] | None = None, num_betas: int = 10) -> None:
        super().__init__()
        try:
            import smplx
            from smplx.vertex_ids import vertex_ids as smplx_vertex_ids
        except ImportError as exc:
            raise BodyModelError("body model 'smpl' needs the smplx package: pip install 'vistracker_ros[smpl]'") from exc
        path = Path(model_path)
        if not path.exists():
            raise BodyModelError(f"SMPL model file {path} does not exist")
        ids = dict(smplx_vertex_ids["smplh"]) if vertex_ids is None else dict(vertex_ids)
        try:
            self.smpl = smplx.SMPL(str(path), vertex_ids=ids, num_betas=num_betas, batch_size=1)
        except Exception as exc:
            raise BodyModelError(f"cannot load SMPL model {path}: {exc}") from exc
        n_verts = self.smpl.v_template.shape[0]
        bad = {k: v for k, v in ids.items() if k in _VERTEX_KEYPOINTS.values() and v >= n_verts}
        if bad:
            raise BodyModelError(f"SMPL model {path} has {n_verts} vertices; keypoint vertex ids out of range: {bad}")
        self.shape_dim = self.smpl.num_betas
        dominant = self.smpl.lbs_weights.argmax(dim=1).numpy()
        joint_part = np.array([PART_NAMES.index(SMPL_JOINT_PARTS[j]) for j in range(len(SMPL_JOINT_PARTS))])
        self._set_topology(torch.as_tensor(np.asarray(self.smpl.faces)), torch.as_tensor(joint_part[dominant]))
        self._vertex_bank = self._surface_keypoints(ids)

    def _surface_keypoints(self, ids: dict[str, int]) -> dict[str, int]:
        out = {name: int(ids[key]) for name, key in _VERTEX_KEYPOINTS.items()}
        rest = self.smpl.v_template.numpy()
        head = self._parts.numpy() == PART_NAMES.index("head")
        for name, (anchor, offset) in _OFFSET_KEYPOINTS.items():
            target = rest[out[anchor]] + np.asarray(offset)
            d = np.where(head, np.linalg.norm(rest - target, axis=1), np.inf)
            out[name] = int(np.argmin(d))
        return out

    @property
    def default_shape(self) -> torch.Tensor:
        return torch.zeros(self.shape_dim)

    def forward(self, params: BodyParams) -> BodyOutput:
        self.check_params(params)
        b = params.batch_size
        full_pose = torch.zeros(b, 23, 3, dtype=params.transl.dtype)
        full_pose[:, [j - 1 for j in _SMPL_MAIN]] = params.body_pose
        out = self.smpl(
            betas=params.shape, global_orient=params.global_orient,
            body_pose=full_pose.reshape(b, 69), transl=None, return_verts=True,
        )
        # smplx rotates about the root joint; move the root joint to transl.
        offset = params.transl[:, None] - out.joints[:, :1]
        vertices = out.vertices + offset
        joints24 = out.joints[:, :24] + offset
        joints = torch.cat([joints24[:, :1], joints24[:, list(_SMPL_MAIN)]], dim=1)
        bank = []
        for name in BANK:
            if name in _JOINT_KEYPOINTS:
                bank.append(joints24[:, _JOINT_KEYPOINTS[name]])
            else:
                bank.append(vertices[:, self._vertex_bank[name]])
        return BodyOutput(vertices=vertices, joints=joints, keypoint_bank=torch.stack(bank, dim=1))
