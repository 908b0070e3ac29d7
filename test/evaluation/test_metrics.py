import numpy as np
import pytest
import trimesh

from vistracker_ros.evaluation import SurfaceSampler, acceleration_error_cm, chamfer_cm, v2v_cm


def test_identical_meshes_give_zero_chamfer():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    s = SurfaceSampler(mesh.faces, n=2000)
    a = s.sample(mesh.vertices, seed=5)
    assert chamfer_cm(a, s.sample(mesh.vertices, seed=5)) == 0.0


def test_known_offset_gives_known_chamfer():
    # A flat square and its copy 3 cm along the normal: every sample's nearest neighbour
    # on the other side is its own copy, 3 cm away, so Chamfer = 3 + 3 cm.
    plane = trimesh.creation.box((1.0, 1.0, 1e-9))
    verts = plane.vertices.copy()
    top = verts[:, 2] > 0
    faces_top = plane.faces[np.all(top[plane.faces], axis=1)]
    s = SurfaceSampler(faces_top, n=3000)
    a = s.sample(verts, seed=1)
    b = s.sample(verts + [0.0, 0.0, 0.03], seed=1)
    assert chamfer_cm(a, b) == pytest.approx(6.0, abs=1e-6)


def test_samples_are_area_uniform():
    # Two squares, one four times the area of the other: samples split 1:4.
    small = trimesh.creation.box((1.0, 1.0, 1e-9))
    big = trimesh.creation.box((2.0, 2.0, 1e-9))
    verts = np.concatenate([small.vertices, big.vertices + [5.0, 0, 0]])
    faces = np.concatenate([small.faces, big.faces + len(small.vertices)])
    pts = SurfaceSampler(faces, n=20_000).sample(verts, seed=0)
    assert np.mean(pts[:, 0] > 2.5) == pytest.approx(0.8, abs=0.01)


def test_v2v_and_acceleration():
    gt = np.zeros((5, 4, 3))
    assert v2v_cm(gt[0] + [0.0, 0.04, 0.0], gt[0]) == pytest.approx(4.0)
    # Constant velocity has no acceleration; a quadratic track has a constant one.
    t = np.arange(5.0)[:, None, None]
    assert np.allclose(acceleration_error_cm(gt + 0.1 * t, gt), 0.0)
    np.testing.assert_allclose(acceleration_error_cm(gt + 0.01 * t**2 * np.array([1.0, 0, 0]), gt), 2.0)
