"""Signed distance to an object template's surface, for contacts and interpenetration.

Distances come from a KD-tree (scipy) over dense area samples of the surface with their
face normals: |d| is the distance to the nearest sample, its sign that of (p − s)·n_s
(negative inside). Near an edge the nearest sample can lie on the other face and give an
outside point the wrong sign, so a point counts as inside only when it lies behind the
planes of all its six nearest samples. (trimesh's ray containment test is exact but
costs ~5 ms per query here.) With 20 000 samples the sampling error is a few millimetres
on BEHAVE-sized objects, below what the contact and penetration checks resolve.
"""
from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from vistracker_ros.objects.templates import ObjectTemplate

__all__ = ["SurfaceDistance"]


class SurfaceDistance:
    """Signed distances (metres) from points in the template frame to its surface."""

    def __init__(self, template: ObjectTemplate, samples: int = 20000, seed: int = 0) -> None:
        mesh = template.mesh()
        points, faces = trimesh.sample.sample_surface(mesh, samples, seed=seed)
        self.points = np.asarray(points, np.float64)
        self.normals = np.asarray(mesh.face_normals[faces], np.float64)
        self._tree = cKDTree(self.points)
        self.bounds = np.asarray(mesh.bounds, np.float64)

    def closest(self, points: np.ndarray):
        """For (N, 3) points: signed distances (N,), nearest surface points (N, 3), their normals (N, 3)."""
        points = np.asarray(points, np.float64)
        dist, idx = self._tree.query(points, workers=-1)
        sign = np.where(np.einsum("nd,nd->n", points - self.points[idx], self.normals[idx]) < 0, -1.0, 1.0)
        check = np.flatnonzero(sign < 0)
        if len(check):
            _, knn = self._tree.query(points[check], k=6, workers=-1)
            behind = np.einsum("nkd,nkd->nk", points[check, None] - self.points[knn], self.normals[knn]) < 0
            sign[check[~behind.all(axis=1)]] = 1.0
        return sign * dist, self.points[idx], self.normals[idx]

    def signed(self, points: np.ndarray, margin: float = 0.1) -> np.ndarray:
        """(N,) signed distances; points further than ``margin`` outside the bounding box get +inf."""
        points = np.asarray(points, np.float64)
        out = np.full(len(points), np.inf)
        near = np.all((points > self.bounds[0] - margin) & (points < self.bounds[1] + margin), axis=1)
        if near.any():
            out[near] = self.closest(points[near])[0]
        return out
