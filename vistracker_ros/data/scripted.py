"""A scripted hold-and-turn sequence with exact ground truth, from the body and object models.

The person stands in front of the camera, sways, bends the knees and turns about the
vertical axis while the object sits between the wrists, in front of the body.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.body import BodyModel, BodyParams
from vistracker_ros.objects import ObjectTemplate
from vistracker_ros.results import FrameResult, Results

__all__ = ["scripted_carry"]


def scripted_carry(model: BodyModel, template: ObjectTemplate, frames: int = 60, fps: float = 30.0,
                   depth: float = 2.6, seed: int = 0) -> Results:
    """Ground-truth results of a scripted sequence; deterministic from the seed."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    yaw = 0.6 * np.sin(2 * np.pi * t / max(t[-1], 1e-6) * 0.5)
    # Canonical y-up, facing +z → camera y-down, facing the camera (−z).
    orient = Rotation.from_euler("x", np.pi) * Rotation.from_euler("y", yaw[:, None])
    transl = np.stack([0.3 * np.sin(2 * np.pi * 0.25 * t), 0.15 + 0.02 * np.sin(2 * np.pi * t), depth + 0.3 * t / t[-1]], 1)
    pose = np.zeros((frames, model.num_joints, 3))
    names = model.joint_names
    bend = 0.25 * (1 - np.cos(2 * np.pi * 0.5 * t))
    for side in ("left", "right"):
        pose[:, names.index(f"{side}_knee"), 0] = bend
        pose[:, names.index(f"{side}_hip"), 0] = -0.5 * bend
        pose[:, names.index(f"{side}_elbow")] = rng.normal(0, 0.2, 3) * np.sin(2 * np.pi * 0.5 * t)[:, None]
    pose[:, names.index("spine2"), 1] = 0.2 * np.sin(2 * np.pi * 0.3 * t)
    shape = rng.uniform(0.2, 0.8, model.shape_dim)
    params = BodyParams.from_numpy({
        "global_orient": orient.as_rotvec(), "body_pose": pose, "transl": transl,
        "shape": np.repeat(shape[None], frames, 0),
    })
    with torch.no_grad():
        out = model(params)
    wrists = out.joints[:, [1 + names.index("left_wrist"), 1 + names.index("right_wrist")]].mean(1).numpy()
    forward = orient.apply([0.0, 0.0, 1.0])
    obj_t = wrists + forward * (0.5 * float(np.ptp(template.vertices[:, 2])) + 0.08)
    obj_r = (orient * Rotation.from_euler("y", 0.5 * yaw[:, None])).as_matrix()
    results = Results(body_model=model.name, object_category=template.name, fps=fps)
    arrays = params.numpy()
    for i in range(frames):
        results.frames.append(FrameResult(
            name=f"t{t[i]:08.3f}", stamp_ns=int(round(t[i] * 1e9)),
            body={k: arrays[k][i] for k in arrays},
            object_rotation=obj_r[i], object_translation=obj_t[i], object_visibility=1.0,
        ))
    return results
