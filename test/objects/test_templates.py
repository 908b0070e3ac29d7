import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vistracker_ros.objects import (
    CATEGORIES, FACE_BUDGET, ObjectTemplateError, Symmetry, build_category, load_template, rotation_angle_deg,
)

BEHAVE = ("backpack basketball boxlarge boxlong boxmedium boxsmall boxtiny chairblack chairwood keyboard "
          "monitor plasticcontainer stool suitcase tablesmall tablesquare toolbox trashbin yogaball yogamat").split()


def test_all_twenty_behave_categories():
    assert tuple(sorted(BEHAVE)) == CATEGORIES


@pytest.mark.parametrize("name", BEHAVE)
def test_template_is_closed_centred_and_in_budget(name):
    t = build_category(name)
    mesh = t.mesh()
    assert FACE_BUDGET[0] <= len(t.faces) <= FACE_BUDGET[1]
    assert mesh.is_watertight, name
    assert np.abs(t.vertices.mean(axis=0)).max() < 1e-5
    assert t.vertices.dtype == np.float32


@pytest.mark.parametrize("name,extent", [("basketball", 0.24), ("yogaball", 0.66), ("boxlong", 0.85), ("yogamat", 0.61)])
def test_real_world_size(name, extent):
    assert np.ptp(build_category(name).vertices, axis=0).max() == pytest.approx(extent, abs=0.01)


def test_chairs_have_seat_height_and_a_back():
    for name in ("chairwood", "chairblack"):
        v = build_category(name).vertices
        assert 0.85 < np.ptp(v[:, 1]) < 1.1  # a back above a seat at ~0.45 m


@pytest.mark.parametrize("name", BEHAVE)
def test_declared_symmetries_map_the_surface_onto_itself(name):
    t = build_category(name)
    sym = t.symmetry
    if sym.kind == "discrete":
        rotations = sym.rotations
    elif sym.kind == "axial":
        rotations = Rotation.from_rotvec(np.outer(np.linspace(0.3, 5.9, 5), sym.axis)).as_matrix()
    elif sym.kind == "spherical":
        rotations = Rotation.random(5, random_state=0).as_matrix()
    else:
        return
    mesh = t.mesh()
    for r in rotations:
        _, dist, _ = trimesh.proximity.closest_point(mesh, t.vertices @ r.T)
        # Polygonal cylinders and spheres are symmetric up to their facets.
        assert dist.max() < 0.006, (name, dist.max())


def test_symmetry_aware_rotation_error():
    r = Rotation.from_euler("y", [[180.0], [30.0]], degrees=True).as_matrix()
    eye = np.repeat(np.eye(3)[None], 2, 0)
    np.testing.assert_allclose(rotation_angle_deg(eye, r), [180.0, 30.0], atol=1e-6)
    np.testing.assert_allclose(Symmetry.box().error_deg(eye, r), [0.0, 30.0], atol=1e-6)
    np.testing.assert_allclose(Symmetry.spherical().error_deg(eye, r), [0.0, 0.0])
    # About its own axis a cylinder is free; tilting the axis is not.
    tilt = Rotation.from_euler("x", 20.0, degrees=True).as_matrix()[None]
    assert Symmetry.axial((0, 1, 0), flip=False).error_deg(np.eye(3)[None], r[1:]) == pytest.approx(0.0, abs=1e-6)
    assert Symmetry.axial((0, 1, 0), flip=False).error_deg(np.eye(3)[None], tilt) == pytest.approx(20.0, abs=1e-6)
    np.testing.assert_allclose(Symmetry.cyclic(4, (0, 1, 0)).error_deg(np.eye(3)[None], r[1:]), [30.0], atol=1e-6)


def test_any_mesh_file_can_be_a_template(tmp_path):
    box = trimesh.creation.box((0.2, 0.3, 0.4))
    box.apply_translation([1.0, 2.0, 3.0])
    path = tmp_path / "crate.obj"
    box.export(path)
    t = load_template(path)
    assert t.name == "crate" and t.symmetry.kind == "none"
    np.testing.assert_allclose(np.ptp(t.vertices, axis=0), [0.2, 0.3, 0.4], atol=1e-6)
    assert np.abs(t.vertices.mean(0)).max() < 1e-6


def test_bad_template_specs_are_named(tmp_path):
    with pytest.raises(ObjectTemplateError, match="nonexistent"):
        load_template("nonexistent_thing")
    broken = tmp_path / "broken.ply"
    broken.write_text("this is not a mesh")
    with pytest.raises(ObjectTemplateError, match="broken.ply"):
        load_template(broken)


@pytest.mark.parametrize("symmetry", [Symmetry.axial((0, 1, 0), flip=False), Symmetry.axial((0, 0, 1), flip=True),
                                      Symmetry.box(), Symmetry.spherical()])
def test_a_track_of_arbitrary_members_becomes_one_continuous_motion(symmetry):
    """A smooth motion whose frames answer random members of their symmetry class: the
    continuous track keeps every frame's class and turns no more between frames than the motion."""
    rng = np.random.default_rng(0)
    motion = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.03, (200, 3)), 0)).as_matrix()
    if symmetry.kind == "axial":
        members = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, 200)[:, None] * np.asarray(symmetry.axis)).as_matrix()
        if symmetry.flip:
            half = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()
            members = np.where(rng.random(200)[:, None, None] < 0.5, members @ half, members)
    elif symmetry.kind == "discrete":
        members = symmetry.rotations[rng.integers(0, len(symmetry.rotations), 200)]
    else:
        members = Rotation.random(200, random_state=1).as_matrix()
    track = symmetry.continuous(motion @ members)
    assert symmetry.error_deg(motion, track).max() < 1e-6
    step = lambda r: rotation_angle_deg(r[:-1], r[1:])  # noqa: E731
    assert step(track).max() <= step(motion).max() + 1e-6
    assert step(motion @ members).max() > 30.0   # the members alone jump
    np.testing.assert_allclose(track[0] @ track[0].T, np.eye(3), atol=1e-9)


def test_frames_that_are_not_trusted_do_not_carry_the_track_on():
    """A box's track with a run of plainly wrong (occluded) rotations: without them the members
    after the run continue the motion before it; through them they need not."""
    rng = np.random.default_rng(1)
    box = Symmetry.box()
    motion = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.02, (120, 3)), 0)).as_matrix()
    rot = motion @ box.rotations[rng.integers(0, 4, 120)]
    rot[40:80] = Rotation.random(40, random_state=2).as_matrix()
    trusted = np.ones(120, bool)
    trusted[40:80] = False
    track = box.continuous(rot, trusted)
    after = rotation_angle_deg(track[80:], motion[80:] @ np.linalg.inv(motion[0]) @ track[0])
    assert after.max() < 1e-6
    assert box.error_deg(rot, track).max() < 1e-6
