"""Hand IK: palms reach reachable targets with the requested palm direction."""
from __future__ import annotations

import numpy as np
import torch

from vistracker_ros.data.ik import HandIK, HandTargets


def test_palms_reach_targets(anny_fitting):
    ik = HandIK(anny_fitting)
    b = 24
    params = anny_fitting.rest_params(b)
    names = anny_fitting.joint_names
    params.body_pose[:, names.index("left_shoulder"), 1] = 0.55
    params.body_pose[:, names.index("right_shoulder"), 1] = -0.55
    y = np.linspace(-0.1, 0.3, b)
    points = np.zeros((b, 2, 3), np.float32)
    points[:, 0] = np.stack([np.full(b, 0.17), y, np.full(b, 0.35)], 1)
    points[:, 1] = np.stack([np.full(b, -0.17), y, np.full(b, 0.35)], 1)
    normals = np.zeros((b, 2, 3), np.float32)
    normals[:, 0], normals[:, 1] = (-1, 0, 0), (1, 0, 0)
    active = np.ones((b, 2), bool)
    active[0, 1] = False
    solved, residual = ik.solve(params, HandTargets(points, normals, active))
    assert residual[active].max() < 0.005
    vertices, bones = anny_fitting.bone_poses(solved)
    centres, palm_normals = ik.palms(vertices, bones, anny_fitting.rest_bone_poses(solved.shape))
    cos = (palm_normals * torch.as_tensor(normals)).sum(-1).numpy()
    assert np.degrees(np.arccos(np.clip(cos[active], -1, 1))).max() < 5.0
    # An inactive hand keeps its pose.
    j = names.index("right_elbow")
    assert torch.equal(solved.body_pose[0, j], params.body_pose[0, j])
