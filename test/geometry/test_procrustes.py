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
