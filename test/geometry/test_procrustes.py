import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vistracker_ros.geometry import KINECT_K1, project, umeyama


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(200, 3))
    r = Rotation.from_rotvec([0.4, -1.0, 0.3]).as_matrix()
    dst = 1.7 * src @ r.T + np.array([0.5, -2.0, 3.0])
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(1.7, rel=1e-9)
    np.testing.assert_allclose(sim.rotation, r, atol=1e-9)
    np.testing.assert_allclose(sim.apply(src), dst, atol=1e-9)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(100, 3))
    sim = umeyama(src, src * np.array([1.0, 1.0, -1.0]))  # a mirror image
    assert np.linalg.det(sim.rotation) == pytest.approx(1.0)


def test_umeyama_rejects_mismatched_arrays():
    with pytest.raises(ValueError, match="equal shape"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)))


def test_projection_and_scaled_intrinsics():
    k = KINECT_K1.scaled(640, 480)
    assert k.fx == pytest.approx(979.784 * 640 / 2048)
    uv = project(np.array([[0.0, 0.0, 2.0], [1.0, -0.5, 2.0]]), k)
    np.testing.assert_allclose(uv[0], [k.cx, k.cy])
    np.testing.assert_allclose(uv[1], [k.cx + k.fx * 0.5, k.cy - k.fy * 0.25])


def test_fill_triangles_takes_pixel_centres_only():
    """A strip 2.2 pixels wide covers the two columns whose centres it holds (OpenCV's fill
    would take the third and fourth its edges touch); a large triangle's pixel count is its
    area; a triangle beyond the image is clipped; a degenerate one fills nothing."""
    from vistracker_ros.geometry import fill_triangles

    quad = np.array([[10.2, 10.1], [12.4, 10.1], [12.4, 110.1], [10.2, 110.1]])
    strip = fill_triangles(quad, np.array([[0, 1, 2], [0, 2, 3]]), (200, 200))
    assert strip.sum() == 200 and strip[:, 10:12].sum() == 200
    tri = np.array([[3.3, 4.1], [150.7, 20.2], [60.1, 170.9]])
    area = 0.5 * abs(np.cross(tri[1] - tri[0], tri[2] - tri[0]))
    assert fill_triangles(tri, np.array([[0, 1, 2]]), (200, 200)).sum() == pytest.approx(area, rel=0.002)
    big = fill_triangles(np.array([[-50.0, -50.0], [300.0, -50.0], [-50.0, 300.0]]), np.array([[0, 1, 2]]), (100, 120))
    assert big.shape == (100, 120) and big.all()
    assert not fill_triangles(np.array([[1.0, 1.0], [5.0, 5.0], [9.0, 9.0]]), np.array([[0, 1, 2]]), (20, 20)).any()
