import pytest
import roma
import torch

from vistracker_ros.body import LAYOUTS, MAIN_JOINTS, PART_NAMES, BodyModelError, BodyParams, ShapedBody, layout_names
from vistracker_ros.body.layouts import side_swap


def random_params(b, j, seed=0):
    g = torch.Generator().manual_seed(seed)
    return BodyParams(
        global_orient=torch.randn(b, 3, generator=g) * 0.6,
        body_pose=torch.randn(b, j, 3, generator=g) * 0.3,
        transl=torch.randn(b, 3, generator=g) + torch.tensor([0.0, 0.0, 3.0]),
        shape=torch.rand(b, 6, generator=g),
    )


def test_shapes_of_both_resolutions(anny_full, anny_fitting):
    p = random_params(3, len(MAIN_JOINTS))
    full, low = anny_full(p), anny_fitting(p)
    assert full.vertices.shape == (3, 13718, 3) and full.vertices.dtype == torch.float32
    assert low.vertices.shape == (3, 1229, 3)
    assert full.joints.shape == low.joints.shape == (3, 1 + len(MAIN_JOINTS), 3)
    assert anny_full.faces.shape[1] == 3 and int(anny_full.faces.max()) == 13717
    assert int(anny_fitting.faces.max()) == 1228
    for layout in LAYOUTS:
        assert anny_full.keypoints(full, layout).shape == (3, len(layout_names(layout)), 3)
    assert len(layout_names("body25")) == 25 and len(layout_names("mediapipe33")) == 33


def test_fitting_keypoints_agree_with_full_within_5mm(anny_full, anny_fitting):
    p = random_params(32, len(MAIN_JOINTS), seed=1)
    with torch.no_grad():
        full, low = anny_full(p), anny_fitting(p)
    for layout in LAYOUTS:
        err = (anny_full.keypoints(full, layout) - anny_fitting.keypoints(low, layout)).norm(dim=-1)
        assert err.mean() < 0.005, (layout, float(err.mean()))
    # One skeleton: the joints agree exactly.
    assert torch.allclose(full.joints, low.joints, atol=1e-5)


def test_the_body_only_rig_poses_like_the_full_rig(anny_fitting, anny_prefit):
    p = random_params(16, len(MAIN_JOINTS), seed=3)
    with torch.no_grad():
        low, body = anny_fitting(p), anny_prefit(p)
    assert len(anny_prefit.model.bone_labels) < len(anny_fitting.model.bone_labels) / 2
    assert torch.allclose(low.joints, body.joints, atol=1e-5)
    moved = (low.vertices - body.vertices).norm(dim=-1)
    assert moved.max() < 0.012 and moved.mean() < 5e-4, (float(moved.max()), float(moved.mean()))
    err = (anny_fitting.keypoints(low, "body25") - anny_prefit.keypoints(body, "body25")).norm(dim=-1)
    assert err.max() < 0.008 and err.mean() < 0.001, (float(err.max()), float(err.mean()))


def test_the_one_shape_skinning_is_the_same_body_with_the_same_gradients(anny_prefit):
    p = random_params(12, len(MAIN_JOINTS), seed=4)
    shape = p.shape[0]
    with torch.no_grad():
        ref = anny_prefit(BodyParams(p.global_orient, p.body_pose, p.transl, shape.expand(12, -1)))
        fast = anny_prefit.shaped(shape)
        vertices = fast.vertices(fast.transforms(p.global_orient, p.body_pose, p.transl))
    assert (vertices - ref.vertices).norm(dim=-1).max() < 1e-5

    def terms(shaped):
        pose = p.body_pose.clone().requires_grad_(True)
        logit = torch.logit(shape).requires_grad_(True)
        body = shaped(torch.sigmoid(logit))
        out = body(p.global_orient, pose, p.transl)
        kp = anny_prefit.keypoints(out, "body25")
        accel = body.acceleration(out.motion)
        (kp.square().sum() + 1e3 * accel.sum()).backward()
        return kp.detach(), accel.detach(), pose.grad, logit.grad

    fast = terms(anny_prefit.shaped)
    generic = terms(lambda s: ShapedBody(anny_prefit, s))
    assert (fast[0] - generic[0]).norm(dim=-1).max() < 1e-5
    assert generic[1].min() > 1e-3 and ((fast[1] - generic[1]).abs() / generic[1]).max() < 1e-4
    for grad_f, grad_g in zip(fast[2:], generic[2:]):   # pose, then shape
        assert ((grad_f - grad_g).norm() / grad_g.norm()) < 1e-4


def test_one_frames_posed_vertices_are_the_models_for_every_shape_a_stream_brings(anny_fitting):
    p = random_params(6, len(MAIN_JOINTS), seed=5)
    with torch.no_grad():
        ref = anny_fitting(p).vertices.numpy()
    for _ in range(2):   # the second pass poses from the kept shaped models
        for i in range(6):
            verts = anny_fitting.posed_vertices({k: getattr(p, k)[i].numpy() for k in
                                                 ("global_orient", "body_pose", "transl", "shape")})
            assert verts.shape == (1229, 3) and abs(verts - ref[i]).max() < 1e-5
    assert len(anny_fitting._shaped_cache) == 4   # the last four shapes, not every one seen


def test_translation_is_the_root_joint_and_orientation_turns_about_it(anny_fitting):
    p = random_params(2, len(MAIN_JOINTS), seed=2)
    out = anny_fitting(p)
    assert torch.allclose(out.joints[:, 0], p.transl, atol=1e-5)
    q = roma.rotvec_to_rotmat(torch.tensor([0.3, -0.5, 0.2]))
    turned = BodyParams(roma.rotmat_to_rotvec(q @ roma.rotvec_to_rotmat(p.global_orient)), p.body_pose, p.transl, p.shape)
    expected = (out.vertices - p.transl[:, None]) @ q.T + p.transl[:, None]
    assert torch.allclose(anny_fitting(turned).vertices, expected, atol=1e-4)


def test_mirrored_body_is_the_body_seen_in_a_flipped_image(anny_prefit):
    p = random_params(6, len(MAIN_JOINTS), seed=4)
    flip = torch.tensor([-1.0, 1.0, 1.0])
    swap = [0] + [1 + int(i) for i in side_swap(MAIN_JOINTS)]
    with torch.no_grad():
        out, mirrored = anny_prefit(p), anny_prefit(anny_prefit.mirror(p))
    joint_err = (out.joints * flip)[:, swap] - mirrored.joints
    assert joint_err.norm(dim=-1).max() < 0.006, float(joint_err.norm(dim=-1).max())
    # Every mirrored vertex lands on the mirrored body's surface (vertex order differs).
    gap = torch.cdist(out.vertices * flip, mirrored.vertices).min(-1).values
    assert gap.max() < 0.008 and gap.mean() < 0.001, (float(gap.max()), float(gap.mean()))
    twice = anny_prefit.mirror(anny_prefit.mirror(p))
    assert torch.allclose(roma.rotvec_to_rotmat(twice.body_pose), roma.rotvec_to_rotmat(p.body_pose), atol=1e-4)


def test_canonical_frame_is_y_up_facing_plus_z(anny_full):
    rest = anny_full.rest_params()
    out = anny_full(rest)
    kp = dict(zip(layout_names("coco17"), anny_full.keypoints(out, "coco17")[0]))
    assert kp["nose"][1] > 0.5 and kp["left_ankle"][1] < -0.6  # head up, feet down (m from mid-hip)
    assert kp["nose"][2] > 0.08  # the face looks along +z
    assert kp["left_shoulder"][0] > 0.1 > -0.1 > kp["right_shoulder"][0]
    height = out.vertices[0, :, 1].max() - out.vertices[0, :, 1].min()
    assert 1.5 < float(height) < 1.9


def test_body_part_labels(anny_full):
    parts = anny_full.vertex_parts
    assert parts.shape == (13718,)
    assert set(torch.unique(parts).tolist()) == set(range(len(PART_NAMES)))
    out = anny_full(anny_full.rest_params())
    v = out.vertices[0]
    lhand = v[parts == PART_NAMES.index("left_forearm")].mean(0)
    lwrist = out.joints[0, 1 + MAIN_JOINTS.index("left_wrist")]
    assert (lhand - lwrist).norm() < 0.12 and lhand[0] > 0.3
    assert v[parts == PART_NAMES.index("head")][:, 1].min() > 0.3
    assert v[parts == PART_NAMES.index("right_foot")][:, 1].max() < -0.6


def test_gradients_reach_every_parameter(anny_fitting):
    p = random_params(2, len(MAIN_JOINTS), seed=4)
    for t in (p.global_orient, p.body_pose, p.transl, p.shape):
        t.requires_grad_(True)
    anny_fitting.keypoints(anny_fitting(p), "body25").square().sum().backward()
    for t in (p.global_orient, p.body_pose, p.transl, p.shape):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0


def test_bad_parameter_shape_names_the_field(anny_fitting):
    p = random_params(2, len(MAIN_JOINTS))
    bad = BodyParams(p.global_orient, p.body_pose[:, :5], p.transl, p.shape)
    with pytest.raises(BodyModelError, match="body_pose"):
        anny_fitting(bad)


def test_unknown_resolution_and_model():
    from vistracker_ros.body import create_body_model

    with pytest.raises(BodyModelError, match="resolution"):
        create_body_model("anny", "huge")
    with pytest.raises(BodyModelError, match="unknown body model"):
        create_body_model("mano")
    with pytest.raises(BodyModelError, match="model_path"):
        create_body_model("smpl")
