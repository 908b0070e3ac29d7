"""SMPL through smplx, on a small fabricated model file in SMPL's pickle layout."""
import pickle

import numpy as np
import pytest
import torch
import trimesh

pytest.importorskip("smplx")

from vistracker_ros.body import MAIN_JOINTS, PART_NAMES, BodyModelError, layout_names  # noqa: E402
from vistracker_ros.body.smpl_body import SMPLBody  # noqa: E402

PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
# Rough SMPL rest joint positions (y up, facing +z, left at +x), metres.
JOINTS = np.array([
    [0, 0, 0], [0.08, -0.08, 0], [-0.08, -0.08, 0], [0, 0.1, 0], [0.1, -0.45, 0], [-0.1, -0.45, 0],
    [0, 0.23, 0], [0.1, -0.85, 0], [-0.1, -0.85, 0], [0, 0.28, 0], [0.1, -0.9, 0.1], [-0.1, -0.9, 0.1],
    [0, 0.5, 0], [0.08, 0.42, 0], [-0.08, 0.42, 0], [0, 0.6, 0.02], [0.18, 0.45, 0], [-0.18, 0.45, 0],
    [0.45, 0.45, 0], [-0.45, 0.45, 0], [0.7, 0.45, 0], [-0.7, 0.45, 0], [0.78, 0.45, 0], [-0.78, 0.45, 0],
], np.float64)


@pytest.fixture(scope="module")
def smpl_file(tmp_path_factory):
    """24 small spheres, one skinned rigidly to each joint."""
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.03)
    nv = len(ball.vertices)
    v = np.concatenate([ball.vertices + j for j in JOINTS])
    f = np.concatenate([ball.faces + k * nv for k in range(24)])
    weights = np.kron(np.eye(24), np.ones((nv, 1)))
    regressor = np.kron(np.eye(24), np.ones((1, nv)) / nv)
    rng = np.random.default_rng(0)
    data = {
        "v_template": v, "f": f.astype(np.uint32), "weights": weights, "J_regressor": regressor,
        "kintree_table": np.array([[p if p >= 0 else 4294967295 for p in PARENTS], list(range(24))], np.int64),
        "shapedirs": rng.normal(0, 1e-3, (len(v), 3, 10)), "posedirs": np.zeros((len(v), 3, 207)),
    }
    path = tmp_path_factory.mktemp("smpl") / "SMPL_NEUTRAL.pkl"
    with open(path, "wb") as fh:
        pickle.dump(data, fh)
    head = 15 * nv
    ids = {"nose": head + 0, "reye": head + 1, "leye": head + 2, "rear": head + 3, "lear": head + 4,
           "LBigToe": 10 * nv, "LSmallToe": 10 * nv + 1, "LHeel": 7 * nv, "RBigToe": 11 * nv,
           "RSmallToe": 11 * nv + 1, "RHeel": 8 * nv}
    for side, wrist in (("l", 22), ("r", 23)):
        for k, tip in enumerate(("thumb", "index", "middle", "ring", "pinky")):
            ids[side + tip] = wrist * nv + k
    return path, ids


def test_smpl_behind_the_same_interface(smpl_file):
    path, ids = smpl_file
    model = SMPLBody(path, vertex_ids=ids)
    assert model.shape_dim == 10 and model.num_joints == len(MAIN_JOINTS)
    p = model.rest_params(2)
    p.transl = torch.tensor([[0.0, 0.0, 3.0], [0.5, -0.2, 2.0]])
    out = model(p)
    assert out.vertices.shape == (2, 24 * 42, 3)
    assert torch.allclose(out.joints[:, 0], p.transl, atol=1e-5)  # transl is the root joint
    coco = dict(zip(layout_names("coco17"), model.keypoints(out, "coco17")[0]))
    assert torch.allclose(coco["left_elbow"], torch.tensor(JOINTS[18], dtype=torch.float32) + p.transl[0], atol=1e-4)
    assert model.keypoints(out, "mediapipe33").shape == (2, 33, 3)
    # The sphere skinned to the left knee belongs to the left (lower) leg.
    assert PART_NAMES[int(model.vertex_parts[4 * 42])] == "left_leg"


def test_smpl_pose_moves_the_child_joints(smpl_file):
    path, ids = smpl_file
    model = SMPLBody(path, vertex_ids=ids)
    p = model.rest_params(1)
    p.body_pose[0, MAIN_JOINTS.index("left_elbow")] = torch.tensor([0.0, 0.0, 1.0])
    out, rest = model(p), model(model.rest_params(1))
    wrist = 1 + MAIN_JOINTS.index("left_wrist")
    assert (out.joints[0, wrist] - rest.joints[0, wrist]).norm() > 0.1
    assert torch.allclose(out.joints[0, 1 + MAIN_JOINTS.index("right_wrist")],
                          rest.joints[0, 1 + MAIN_JOINTS.index("right_wrist")], atol=1e-5)


def test_smpl_errors_name_the_file(tmp_path, smpl_file):
    with pytest.raises(BodyModelError, match="does not exist"):
        SMPLBody(tmp_path / "missing.pkl")
    path, _ = smpl_file
    with pytest.raises(BodyModelError, match="out of range"):
        SMPLBody(path)  # smplx's default vertex ids assume 6890 vertices
