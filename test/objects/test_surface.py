"""Signed distances to templates: exact on a box, right signs next to its edges."""
from __future__ import annotations

import numpy as np

from vistracker_ros.objects import build_category
from vistracker_ros.objects.surface import SurfaceDistance


def _box_sdf(p, half):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def test_box_distances_match_the_analytic_sdf():
    box = build_category("boxmedium")
    half = np.ptp(box.vertices, axis=0) / 2
    centre = (box.vertices.max(0) + box.vertices.min(0)) / 2
    surface = SurfaceDistance(box)
    rng = np.random.default_rng(0)
    points = centre + rng.uniform(-1.4, 1.4, (4000, 3)) * half
    d, closest, _ = surface.closest(points)
    exact = _box_sdf(points - centre, half)
    near = np.abs(exact) < 0.1
    assert np.abs(d[near] - exact[near]).max() < 0.01
    assert np.all(np.sign(d[np.abs(exact) > 0.01]) == np.sign(exact[np.abs(exact) > 0.01]))
    # Just outside an edge, where the nearest sample may lie on the other face.
    edge = centre + half * np.array([1.0, 1.0, 0.0]) + np.array([0.004, -0.012, 0.0])
    assert surface.closest(edge[None])[0][0] > 0
    assert np.isinf(surface.signed(centre[None] + [0.0, 1.0, 0.0])[0])
