"""SIF-Net's training labels from ground-truth meshes: query points and what the field must say there.

Query points (as the authors' code): a few percent uniform in the box around the body
centre, the rest around surface samples of the object and the body, offset by Gaussians of
σ 8, 2 and 0.3 cm. At each point: the unsigned distance to the human and to the object
(metres) and the body part of the nearest body surface point. The authors labelled
online, 1–2 s per sample; here a KD-tree over dense surface samples (scipy) labels 4 096
points in a few milliseconds, and the labels are computed once per frame (sifnet.dataset).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from vistracker_ros.sifnet.inputs import HALF_EXTENT

__all__ = ["SIGMAS", "SurfaceSamples", "sample_queries"]

SIGMAS = (0.08, 0.02, 0.003)   # metres, the three shells of near-surface query points
UNIFORM = 0.04                 # share of query points uniform in the box
OBJECT_SHARE = 0.6             # of the near-surface points, the share around the object
RAY_SHARE = 0.15               # share of query points on the camera rays through the object, off its depth
RAY_OFFSETS = (0.05, 1.2)      # metres nearer or farther along the ray than the object's surface sample
FAR = 0.25                     # metres: distances beyond are stored as this (the loss clamps at 0.1)


class SurfaceSamples:
    """Unsigned distances to a surface given by dense samples with their normals (the object's
    signed distances for contacts are ``objects.SurfaceDistance``'s; labels need no sign, but
    millimetres near the surface, where the 0.3 cm shell of query points lies).

    The nearest sample alone overstates the distance of a point near the surface by up to
    half the sample spacing; the distance to the sample's tangent plane does not, so the
    tangential part of the offset is shortened by that half spacing (exact for a plane).

    points (S, 3), normals (S, 3) unit, area: the surface's area in m² (sets the spacing);
    labels (S,) optional integers carried to the queries (the body part of each sample).
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray, area: float, labels: np.ndarray | None = None) -> None:
        self.points = np.asarray(points, np.float64)
        self.normals = np.asarray(normals, np.float64)
        self.labels = labels
        self.half_spacing = 0.5 * np.sqrt(area / len(self.points))
        self._tree = cKDTree(self.points)

    def distance(self, queries: np.ndarray, up_to: float = FAR) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) metres → unsigned distances (N,) metres, ``up_to`` where farther (a bounded
        search is ~30× faster on far points), and the nearest samples' indices (N,), −1 where far."""
        q = np.asarray(queries, np.float64)
        dist, idx = self._tree.query(q, distance_upper_bound=up_to)
        far = ~np.isfinite(dist)
        idx[far] = 0
        off = q - self.points[idx]
        normal = np.einsum("nd,nd->n", off, self.normals[idx])
        tangent2 = np.maximum(np.einsum("nd,nd->n", off, off) - normal ** 2, 0.0)
        tangent = np.maximum(np.sqrt(tangent2) - self.half_spacing, 0.0)
        d = np.minimum(np.sqrt(normal ** 2 + tangent ** 2), up_to)
        d[far] = up_to
        idx[far] = -1
        return d, idx


def sample_queries(rng: np.random.Generator, body_points: np.ndarray, object_points: np.ndarray, centre: np.ndarray,
                   n: int, uniform: float = UNIFORM, object_share: float = OBJECT_SHARE,
                   on_rays: float = 0.0) -> np.ndarray:
    """(n, 3) query points, metres (camera frame): ``uniform`` of them in the cube of ±HALF_EXTENT
    around centre (3,), then ``on_rays`` of them on the camera's rays through the object's surface
    samples (S, 3), nearer or farther than the sample by RAY_OFFSETS; the rest around the surface
    samples of the object (``object_share``) and the body, one third at each of SIGMAS. An empty
    object takes no share.

    The ray points are where the test-time search starts (sifnet.predict): along an object pixel's
    ray the image features are the same at every depth, and without points there the field learns
    too little of where on the ray the object is not (spurious zeros along it)."""
    n_uniform = int(round(n * uniform))
    n_ray = int(round(n * on_rays)) if len(object_points) else 0
    n_near = n - n_uniform - n_ray
    n_obj = int(round(n_near * object_share)) if len(object_points) else 0
    parts = [centre + rng.uniform(-HALF_EXTENT, HALF_EXTENT, (n_uniform, 3))]
    if n_ray:
        base = object_points[rng.integers(len(object_points), size=n_ray)]
        step = rng.uniform(*RAY_OFFSETS, n_ray) * rng.choice([-1.0, 1.0], n_ray)
        length = np.linalg.norm(base, axis=1)
        parts.append(base * (np.maximum(length + step, 0.2) / length)[:, None])
    for surface, count in ((object_points, n_obj), (body_points, n_near - n_obj)):
        if count == 0:
            continue
        base = surface[rng.integers(len(surface), size=count)]
        sigma = np.asarray(SIGMAS)[np.arange(count) % len(SIGMAS)]
        parts.append(base + rng.normal(size=(count, 3)) * sigma[:, None])
    return np.concatenate(parts).astype(np.float32)
