"""SIF-Net's inputs: the image crop around person and object, and the SMPL-T triplane.

Crop (as the authors' code): a square around the union of the person and object masks,
resized to ``CROP`` pixels, with channels RGB×(person ∪ object), person mask, object mask.
Triplane: orthographic silhouettes of the SMPL-T mesh over ±``HALF_EXTENT`` m around the
body centre (the root joint, mid-hip), camera-frame axes, views right (z, y), back (−x, y)
and top (x, −z). A query point p samples the image features at its projection into the
crop and the triplane features at (p − centre) in each view, both with grid_sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from vistracker_ros.body import BodyParams
from vistracker_ros.errors import VistrackerError

__all__ = ["CROP", "HALF_EXTENT", "TRIPLANE", "Crop", "FramePreparer", "MeshSampler", "SifNetInputError", "crop_box", "crop_image",
           "image_coords", "TriplaneRenderer", "triplane_coords"]

CROP = 160            # pixels of the square crop fed to the image encoder
TRIPLANE = 64         # pixels of each triplane silhouette
HALF_EXTENT = 1.0     # metres the triplane covers on each side of the body centre
_MARGIN = 0.15        # the crop's border around the masks, as a fraction of their extent
MASK_STRIDE = 4       # the masks the point decoder samples: the crop at 1/4 resolution


class SifNetInputError(VistrackerError, ValueError):
    """A frame SIF-Net cannot take (no person and no object in its masks)."""


@dataclass(frozen=True)
class Crop:
    """The square image region [x0, x0 + size) × [y0, y0 + size), in pixel edges (pixel i spans [i − ½, i + ½))."""

    x0: float
    y0: float
    size: float

    def to_dict(self) -> dict:
        return {"x0": self.x0, "y0": self.y0, "size": self.size}


def crop_box(person_mask: np.ndarray, object_mask: np.ndarray) -> Crop:
    """The square around both masks (H, W) bool, with a margin; may reach outside the image."""
    union = person_mask | object_mask
    ys, xs = np.nonzero(union)
    if not len(xs):
        raise SifNetInputError("both masks are empty")
    x_lo, x_hi, y_lo, y_hi = xs.min() - 0.5, xs.max() + 0.5, ys.min() - 0.5, ys.max() + 0.5
    size = max(x_hi - x_lo, y_hi - y_lo) * (1 + 2 * _MARGIN)
    return Crop(float((x_lo + x_hi - size) / 2), float((y_lo + y_hi - size) / 2), float(size))


def crop_image(image: np.ndarray, person_mask: np.ndarray, object_mask: np.ndarray, crop: Crop,
               res: int = CROP) -> np.ndarray:
    """(5, res, res) float32: RGB×(person ∪ object) in [0, 1], person mask, object mask.

    image (H, W, 3) uint8 RGB; masks (H, W) bool. Outside the image is zero."""
    s = crop.size / res
    # Only the pixels the warp can read (the box and two pixels round it) are stacked: the
    # rest of the image would be converted for nothing. Within the image, the same result.
    h, w = person_mask.shape
    x_lo, y_lo = max(0, int(np.floor(crop.x0)) - 2), max(0, int(np.floor(crop.y0)) - 2)
    x_hi, y_hi = min(w, int(np.ceil(crop.x0 + crop.size)) + 3), min(h, int(np.ceil(crop.y0 + crop.size)) + 3)
    if x_lo >= x_hi or y_lo >= y_hi:
        x_lo, y_lo, x_hi, y_hi = 0, 0, w, h
    image, person_mask, object_mask = (a[y_lo:y_hi, x_lo:x_hi] for a in (image, person_mask, object_mask))
    # dst pixel centre j ↔ source x = x0 − ½ + (j + ½)·s, in OpenCV's pixel-centre coordinates.
    warp = np.array([[s, 0, crop.x0 - x_lo - 0.5 + 0.5 * s], [0, s, crop.y0 - y_lo - 0.5 + 0.5 * s]], np.float64)
    flags = cv2.INTER_AREA | cv2.WARP_INVERSE_MAP if s > 1 else cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    union = (person_mask | object_mask).astype(np.float32)
    stack = np.concatenate([image.astype(np.float32) / 255.0 * union[..., None],
                            person_mask[..., None].astype(np.float32), object_mask[..., None].astype(np.float32)], -1)
    out = cv2.warpAffine(stack, warp, (res, res), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return np.ascontiguousarray(out.transpose(2, 0, 1))


def image_coords(points: torch.Tensor, k: torch.Tensor, crop: torch.Tensor) -> torch.Tensor:
    """grid_sample coordinates (align_corners=False) in the crop of camera-frame points.

    points (B, N, 3) metres; k (B, 4) fx, fy, cx, cy; crop (B, 3) x0, y0, size → (B, N, 2) in [-1, 1]
    inside the crop."""
    z = points[..., 2:3].clamp(min=1e-3)
    uv = points[..., :2] / z * k[:, None, :2] + k[:, None, 2:4]
    return (uv - (crop[:, None, :2] - 0.5)) / crop[:, None, 2:3] * 2 - 1


def triplane_coords(relative: torch.Tensor) -> torch.Tensor:
    """(B, N, 3) points minus the body centre, metres → (3, B, N, 2) grid_sample coordinates of the
    right (z, y), back (−x, y) and top (x, −z) views."""
    x, y, z = relative.unbind(-1)
    views = torch.stack([torch.stack([z, y], -1), torch.stack([-x, y], -1), torch.stack([x, -z], -1)])
    return views / HALF_EXTENT


class MeshSampler:
    """Fixed area samples of meshes of one topology: the same faces and barycentric weights for
    every pose, so each posed mesh is sampled by one gather (no per-frame sampling). The
    evaluation's ``SurfaceSampler`` draws anew by each posed mesh's own areas, as the paper's
    Chamfer distance does; here the areas of one mesh of the topology set them once.

    Args:
        faces: (F, 3) triangle indices; rest_vertices: (V, 3) a mesh of the topology (sets the areas).
    """

    def __init__(self, faces: np.ndarray, rest_vertices: np.ndarray, samples: int, seed: int = 0) -> None:
        self.faces = np.asarray(faces, np.int64)
        v = np.asarray(rest_vertices, np.float64)
        area = 0.5 * np.linalg.norm(np.cross(v[self.faces[:, 1]] - v[self.faces[:, 0]],
                                             v[self.faces[:, 2]] - v[self.faces[:, 0]]), axis=1)
        rng = np.random.default_rng(seed)
        self.face = rng.choice(len(self.faces), samples, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(samples)), rng.random(samples)
        self.bary = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], 1).astype(np.float32)

    def __len__(self) -> int:
        return len(self.face)

    def points(self, vertices: np.ndarray) -> np.ndarray:
        """(samples, 3) the samples of a mesh (V, 3) of this topology."""
        tri = np.asarray(vertices, np.float32)[self.faces[self.face]]
        return np.einsum("sk,skd->sd", self.bary, tri)

    def normals(self, vertices: np.ndarray) -> np.ndarray:
        """(samples, 3) unit normals of the samples' faces."""
        tri = np.asarray(vertices, np.float64)[self.faces[self.face]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


class TriplaneRenderer:
    """Orthographic silhouettes of meshes of one topology, (3, res, res) float32 per mesh.

    The mesh is drawn as fixed area samples splatted onto the pixels: ~0.5 ms per body,
    where rasterising its triangles one by one with OpenCV takes ~30 ms (cv2.fillPoly on a
    list of triangles applies the even-odd rule, so overlapping triangles cancel). At 3 cm
    pixels a sample every ~1.2 cm leaves no holes in a body's silhouette.
    """

    def __init__(self, faces: np.ndarray, rest_vertices: np.ndarray, samples: int = 12000, res: int = TRIPLANE) -> None:
        self.sampler = MeshSampler(faces, rest_vertices, samples)
        self.res = res

    def __call__(self, vertices: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """(3, res, res) silhouettes of a mesh (V, 3) in the camera frame around centre (3,)."""
        rel = torch.from_numpy(self.sampler.points(vertices) - np.asarray(centre, np.float32))[None]
        uv = triplane_coords(rel)[:, 0].numpy()                      # (3, S, 2) in [-1, 1]
        px = np.floor((uv + 1) * 0.5 * self.res).astype(np.int64)   # pixel j spans [j, j + 1)
        out = np.zeros((3, self.res * self.res), np.float32)
        for i in range(3):
            ok = np.all((px[i] >= 0) & (px[i] < self.res), axis=1)
            out[i, px[i, ok, 1] * self.res + px[i, ok, 0]] = 1.0
        return out.reshape(3, self.res, self.res)


class FramePreparer:
    """What SIF-Net needs of a frame before any query: the crop, the small masks, the triplane.

    Shared by training (sifnet.dataset) and inference (sifnet.predict), so both see the same
    inputs. ``body_model``: the topology the triplane is drawn from (Anny 'fitting')."""

    def __init__(self, body_model, crop: int = CROP) -> None:
        self.body_model, self.crop = body_model, crop
        with torch.no_grad():
            rest = body_model(body_model.rest_params()).vertices[0].numpy()
        self.triplane = TriplaneRenderer(body_model.faces.numpy(), rest)

    def body_vertices(self, body: dict[str, np.ndarray]) -> np.ndarray:
        """(T, V, 3) meshes of T bodies (BodyParams arrays), metres."""
        with torch.no_grad():
            return self.body_model(BodyParams.from_numpy(body)).vertices.numpy()

    def image(self, image: np.ndarray, person_mask: np.ndarray, object_mask: np.ndarray):
        """→ crop (5, R, R) float32, masks (2, R/4, R/4) float32, the Crop."""
        box = crop_box(person_mask, object_mask)
        crop = crop_image(image, person_mask, object_mask, box, self.crop)
        r = self.crop // MASK_STRIDE
        masks = crop[3:5].reshape(2, r, MASK_STRIDE, r, MASK_STRIDE).mean((2, 4))
        return crop, masks, box
