"""Generated sequences: masks against projected meshes, visibility against pixel counts,
keypoint files against the layout, determinism, splits and program coverage."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from vistracker_ros.body import BodyParams
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.data.engine import benchmark_plan
from vistracker_ros.data.programs import PROGRAMS
from vistracker_ros.data.scene import SPLITS
from vistracker_ros.geometry import fill_triangles, project
from vistracker_ros.objects import CATEGORIES, build_category


def test_masks_match_projected_meshes(generated, anny_full):
    folder, _ = generated
    seq = BehaveSequence(folder)
    gt = seq.ground_truth()
    template = build_category("boxmedium")
    for i in (0, len(seq) // 2, len(seq) - 1):
        frame = seq.frame(i)
        f = gt.frames[i]
        with torch.no_grad():
            verts = anny_full(BodyParams.from_numpy({k: v[None] for k, v in f.body.items()})).vertices[0].numpy()
        body = fill_triangles(project(verts, seq.intrinsics), anny_full.faces.numpy(), frame.person_mask.shape)
        obj = fill_triangles(project(template.posed(f.object_rotation, f.object_translation), seq.intrinsics),
                             template.faces, frame.person_mask.shape)
        # Both fill pixel centres, so they agree to the pixel (here exactly), but for a centre on an edge.
        assert (frame.object_full_mask ^ obj).sum() <= 0.002 * obj.sum() + 2
        assert (frame.object_mask & ~frame.object_full_mask).sum() == 0
        # The person mask is the body silhouette minus what the object hides in front.
        assert (frame.person_mask & ~body).sum() <= 0.002 * body.sum() + 2
        unhidden = body & ~obj
        assert (unhidden & ~frame.person_mask).sum() <= 0.002 * unhidden.sum() + 2
        assert frame.person_mask.sum() > 100


def test_visibility_is_the_pixel_ratio(generated):
    folder, stats = generated
    seq = BehaveSequence(folder)
    gt = seq.ground_truth()
    for i in range(len(seq)):
        frame = seq.frame(i)
        expected = frame.object_mask.sum() / max(frame.object_full_mask.sum(), 1)
        assert gt.frames[i].object_visibility == pytest.approx(expected, abs=1e-6)
        assert stats["visibility"][i] == pytest.approx(expected, abs=1e-6)
        assert not (frame.object_mask & frame.person_mask).any()


def test_keypoint_files_follow_body25(generated, anny_full):
    folder, _ = generated
    seq = BehaveSequence(folder)
    gt = seq.ground_truth()
    errors = []
    for i in range(len(seq)):
        doc = json.loads((folder / seq.frames[i] / "k1.color.json").read_text())
        assert len(doc["body_joints"]) == 75 and len(doc["body_joints_gt"]) == 75
        det = np.asarray(doc["body_joints"]).reshape(25, 3)
        clean = np.asarray(doc["body_joints_gt"]).reshape(25, 3)
        assert np.all((det[:, 2] >= 0) & (det[:, 2] <= 1))
        f = gt.frames[i]
        with torch.no_grad():
            out = anny_full(BodyParams.from_numpy({k: v[None] for k, v in f.body.items()}))
        uv = project(anny_full.keypoints(out, "body25")[0].numpy(), seq.intrinsics)
        np.testing.assert_allclose(clean[:, :2], uv, atol=2e-3)
        seen = det[:, 2] > 0.4
        errors.append(np.linalg.norm(det[seen, :2] - uv[seen], axis=1))
    # Detector-like noise: a few pixels typical, not exact, not wild.
    err = np.concatenate(errors)
    assert 0.5 < np.median(err) < 8.0


def test_generation_is_deterministic(engine, small_spec, generated, tmp_path):
    folder, _ = generated
    again = tmp_path / "again"
    engine.generate(small_spec, again, frames=16)
    assert (again / "gt.json").read_text() == (folder / "gt.json").read_text()
    name = sorted(p.name for p in folder.iterdir() if p.is_dir())[7]
    assert (again / name / "k1.color.json").read_text() == (folder / name / "k1.color.json").read_text()
    a = cv2.imread(str(again / name / "k1.obj_rend_mask.png"))
    b = cv2.imread(str(folder / name / "k1.obj_rend_mask.png"))
    assert np.array_equal(a, b)


def test_contacts_where_the_object_is_held(generated):
    folder, stats = generated
    gt = BehaveSequence(folder).ground_truth()
    hands = [f for f in gt.frames if any(f.contacts["hands"])]
    assert stats["hand_contact_cm"], "a hold-and-turn sequence has hand contact frames"
    assert np.median(stats["hand_contact_cm"]) < 2.0
    touching = [bool({"left_forearm", "right_forearm"} & set(f.contacts["parts"])) for f in hands]
    assert np.mean(touching) >= 0.8


def test_programs_cover_all_categories():
    covered = {c for p in PROGRAMS.values() for c in p.categories}
    assert len(PROGRAMS) >= 8
    assert covered == set(CATEGORIES)


def test_benchmark_splits_do_not_overlap():
    plan = benchmark_plan("full")
    assert len(plan["test"]) >= 20 and all(j.frames >= 300 for j in plan["test"])
    assert {j.spec.category for j in plan["test"]} == set(CATEGORIES)
    colors = {s: {tuple(np.round(j.spec.colors["object"], 3)) for j in plan[s]} for s in SPLITS}
    seeds = {s: {j.spec.seed + 10**7 * SPLITS.index(s) for j in plan[s]} for s in SPLITS}
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                assert not colors[a] & colors[b]
                assert not seeds[a] & seeds[b]
    # Subjects: each split's phenotypes come from its own pool.
    from vistracker_ros.data.scene import split_pool
    pools = {s: split_pool(s, 0)["subjects"] for s in SPLITS}
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                d = np.linalg.norm(pools[a][:, None] - pools[b][None], axis=-1)
                assert d.min() > 0.05
    names = [j.name for s in SPLITS for j in plan[s]]
    assert len(names) == len(set(names))


def _step_deg(rotations: np.ndarray) -> np.ndarray:
    """(T, 3, 3) → (T−1,) angle of each frame-to-frame turn, degrees."""
    from scipy.spatial.transform import Rotation
    return np.degrees(Rotation.from_matrix(np.transpose(rotations[:-1], (0, 2, 1)) @ rotations[1:]).magnitude())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_programs_move_at_human_speed(seed):
    """Every program's body turns and walks, and its scripted object turns, at human speeds,
    however short the random phase durations come out."""
    from vistracker_ros.data.interaction import _object_track
    from vistracker_ros.data.motion import TURN_RATE, WALK_SPEED, yaw_matrix
    from vistracker_ros.data.programs import Context

    fps = 30.0
    for program in PROGRAMS.values():
        template = build_category(program.categories[seed % len(program.categories)])
        for k in range(4):
            ctx = Context(np.random.default_rng([seed, k]), template, 300, fps)
            plan = program.build(ctx).fit(300)
            a = plan.timeline.arrays()
            assert len(plan.script.mode) == len(plan.script.grip_weight) == len(a["heading"]) == 300
            assert np.abs(np.diff(a["heading"])).max() <= 1.5 * TURN_RATE / fps + 1e-6, program.name
            assert np.linalg.norm(np.diff(a["root_xz"], axis=0), axis=1).max() <= 1.5 * WALK_SPEED / fps + 1e-6
            root_t = np.stack([a["root_xz"][:, 0], np.zeros(300), a["root_xz"][:, 1]], 1)
            rot = _object_track(plan, yaw_matrix(a["heading"]), root_t, template.vertices)[0]
            assert _step_deg(rot).max() < 15.0, program.name


def test_a_side_grip_does_not_spin_the_object():
    """Palms on opposite faces fix the object's position and the line between the hands, not
    its roll about that line: following the hands turns it by the line's turn alone."""
    from scipy.spatial.transform import Rotation

    from vistracker_ros.data.interaction import _follow_hands
    from vistracker_ros.data.programs import Grip

    grip = Grip(np.array([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]]), np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), (True, True))
    tilt = Rotation.from_euler("z", 10, degrees=True).as_matrix()   # the hands' line tilted by 10°
    roll = Rotation.from_euler("x", 35, degrees=True).as_matrix()   # the object's own roll about it
    standoff = 0.02
    centre = np.array([0.1, 1.0, 0.5])
    surface = (tilt @ grip.points.T).T + centre
    normals = (tilt @ grip.normals.T).T
    palms = (surface - standoff * normals)[None]
    rot, trans = roll[None].copy(), np.array([[0.1, 1.05, 0.5]])
    _follow_hands(rot, trans, grip, palms, normals[None], np.ones((1, 2), bool), np.ones(1), np.zeros(1, bool), standoff)
    np.testing.assert_allclose(rot[0], tilt @ roll, atol=1e-6)
    np.testing.assert_allclose(trans[0], centre, atol=1e-6)


def test_palms_under_an_object_set_its_roll():
    """Palms under a long object (normals across the line between the hands) fix its roll
    too: the object turns with the palms about that line."""
    from scipy.spatial.transform import Rotation

    from vistracker_ros.data.interaction import _follow_hands
    from vistracker_ros.data.programs import Grip

    grip = Grip(np.array([[0.4, -0.05, 0.0], [-0.4, -0.05, 0.0]]), np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]), (True, True))
    roll = Rotation.from_euler("x", 20, degrees=True).as_matrix()   # the palms tipped about the hands' line
    standoff = 0.02
    surface = (roll @ grip.points.T).T
    normals = (roll @ grip.normals.T).T
    palms = (surface - standoff * normals)[None]
    rot, trans = np.eye(3)[None].copy(), np.zeros((1, 3))
    _follow_hands(rot, trans, grip, palms, normals[None], np.ones((1, 2), bool), np.ones(1), np.zeros(1, bool), standoff)
    np.testing.assert_allclose(rot[0], roll, atol=1e-6)
    np.testing.assert_allclose(trans[0], 0.0, atol=1e-6)


@pytest.mark.parametrize("program, category, seed, phases", [
    ("drag_by_handle", "suitcase", 3, {"tip", "drag", "release"}), ("carry_long", "boxlong", 3, {"lift", "put_down"})])
def test_the_object_moves_without_jumps(engine, program, category, seed, phases):
    """The realised object (after the hands are followed and the body cleared) moves at most a
    few centimetres a frame: through the tip and the drag, when let go, and through a lift and a
    put-down. Before, a tipped suitcase was lifted 61 cm to the hand and dropped back in one
    frame, one let go jumped back 39 cm to where its script had it (and stayed tipped on its
    edge), and a long box carried swung 25 cm in a frame as the body was cleared out of it."""
    from vistracker_ros.data.scene import sample_scene, split_pool

    spec = sample_scene(seed, "test", program, category, split_pool("test", 0))
    inter, _ = engine.interaction(spec, 150, 30.0)
    assert phases <= set(inter.phase), set(inter.phase)
    step = np.linalg.norm(np.diff(inter.object_translation, axis=0), axis=1)
    assert step.max() < 0.12, (step.max(), inter.phase[int(step.argmax()) + 1])
    if program == "drag_by_handle":   # tipped and dragged on its wheels: its lowest point on the floor
        template = build_category(category)
        low = np.array([(template.vertices @ r.T + t)[:, 1].min() for r, t, p in
                        zip(inter.object_rotation, inter.object_translation, inter.phase) if p in ("tip", "drag")])
        assert np.abs(low).max() < 0.01, np.abs(low).max()
        # Let go, it falls back onto its base: upright from SETTLE_FRAMES after the release on.
        from vistracker_ros.data.interaction import SETTLE_FRAMES

        first = inter.phase.index("release")
        assert (inter.object_rotation[:first, 1, 1] < 0.9).any()        # tipped before
        assert inter.object_rotation[first + SETTLE_FRAMES:, 1, 1].min() > 0.999
