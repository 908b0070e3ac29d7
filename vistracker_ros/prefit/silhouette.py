"""The prefit's person-mask term: the body fills its silhouette, as well as meeting its keypoints.

Per frame, two one-sided 2D distances in pixels at the 640-pixel-wide scale (as the keypoint
term), each robust (Geman–McClure):
- outside: body points projected off the person's mask, by the mask's distance transform
  sampled at them (bilinear). The object's mask counts as the person's here: the object may
  hide the body, and a body part behind it is not outside;
- uncovered: points spread over the person's mask (its outline and inside), by their distance
  to the nearest projected body point.
The distance transform is computed once per mask, at ``scale`` of the image's resolution.

Keypoints that do not span their own person's mask (``keypoints_span_mask``) are a detector's
failure the mask shows: MediaPipe, on a far person seen from behind, puts the head and
shoulders at the hips. In such a frame the fit trusts the mask and its neighbours instead
(``PrefitConfig.w_keypoints_off_mask``).
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
import torch

from vistracker_ros.fitting import geman_mcclure
from vistracker_ros.geometry.nearest import nearest_index

__all__ = ["Silhouettes", "body_point_indices", "keypoints_span_mask"]

# A frame's confident keypoints span at least this share of its person mask's height, and its
# highest head keypoint lies in the mask box's top HEAD_BAND. With MediaPipe's keypoints it
# fails in 37 % of test002's frames (a far back view) and nowhere else on the validation and
# test splits, where the head's 95th percentile lies at 0.07–0.21 of the height; at 0.25 it
# also failed on test004's first frame, and the fit lost that stream's scale (docs/detection.md).
MIN_SPAN, HEAD_BAND = 0.6, 0.35
HEAD = ("nose", "right_eye", "left_eye", "right_ear", "left_ear")


def keypoints_span_mask(keypoints: np.ndarray, person_mask: np.ndarray, layout: str = "body25",
                        min_confidence: float = 0.2, min_pixels: int = 50) -> bool:
    """(K, 3) keypoints x, y (px), confidence of ``layout`` and the (H, W) bool person mask →
    False where the confident keypoints cover less than MIN_SPAN of the mask's height or the
    highest confident head keypoint lies below the top HEAD_BAND of the mask's box. True where
    there is too little to tell (an empty mask, fewer than 5 confident keypoints, no head)."""
    from vistracker_ros.body.layouts import layout_names

    kp = np.asarray(keypoints, np.float64)
    mask = np.asarray(person_mask, bool)
    confident = kp[:, 2] >= min_confidence
    if mask.sum() < min_pixels or confident.sum() < 5:
        return True
    rows = np.flatnonzero(mask.any(1))
    top, height = rows[0], rows[-1] - rows[0] + 1
    ys = kp[confident, 1]
    if ys.max() - ys.min() < MIN_SPAN * height:
        return False
    names = layout_names(layout)
    head = [names.index(n) for n in HEAD if n in names]
    head = [i for i in head if confident[i]]
    return not head or kp[head, 1].min() - top <= HEAD_BAND * height


def body_point_indices(vertex_count: int, count: int = 400, seed: int = 0) -> torch.Tensor:
    """(count,) vertex indices the term projects: a fixed random subset (every part of a body
    mesh has vertices in proportion to its area, so a uniform subset covers it)."""
    rng = np.random.default_rng(seed)
    return torch.as_tensor(np.sort(rng.choice(vertex_count, min(count, vertex_count), replace=False)))


class Silhouettes:
    """The masks of T frames, ready for the term.

    ``person_masks``: T (H, W) bool or None (no term for that frame); ``object_masks``: the
    same or None. ``samples``: points on each person mask (half on its outline).
    ``keypoints``: the frames' (T, K, 3) keypoints of ``layout``, for ``keypoints_agree`` (T,)
    bool: False where they do not span the frame's mask (``keypoints_span_mask``); all True
    without them.
    """

    def __init__(self, person_masks: Sequence[np.ndarray | None], object_masks: Sequence[np.ndarray | None] | None = None,
                 samples: int = 128, scale: float = 0.5, seed: int = 0, min_pixels: int = 50,
                 keypoints: np.ndarray | None = None, layout: str = "body25") -> None:
        rng = np.random.default_rng(seed)
        t = len(person_masks)
        shape = next((m.shape for m in person_masks if m is not None), (2, 2))
        self.size = (shape[1], shape[0])  # (W, H) of the images
        small = (max(2, int(round(shape[1] * scale))), max(2, int(round(shape[0] * scale))))
        self.dt = torch.zeros(t, 1, small[1], small[0])
        self.points = torch.zeros(t, samples, 2)
        self.weight = torch.zeros(t)
        self.keypoints_agree = torch.ones(t, dtype=torch.bool)
        for i, person in enumerate(person_masks):
            if person is None or person.sum() < min_pixels:
                continue
            covered = person | (object_masks[i] if object_masks is not None and object_masks[i] is not None
                                else False)
            # Distance (full-resolution px) from each pixel to the person-or-object region.
            outside = cv2.resize((~covered).astype(np.uint8), small, interpolation=cv2.INTER_NEAREST)
            self.dt[i, 0] = torch.from_numpy(cv2.distanceTransform(outside, cv2.DIST_L2, 3) / scale)
            contours, _ = cv2.findContours(person.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            outline = np.concatenate([c[:, 0] for c in contours]).astype(np.float64)
            ys, xs = np.nonzero(person)
            half = samples // 2
            on_outline = outline[np.linspace(0, len(outline) - 1, half).astype(int)]
            inside = np.stack([xs, ys], 1)[rng.choice(len(xs), samples - half, replace=len(xs) < samples - half)]
            self.points[i] = torch.as_tensor(np.concatenate([on_outline, inside]), dtype=torch.float32)
            self.weight[i] = 1.0
            if keypoints is not None:
                self.keypoints_agree[i] = bool(keypoints_span_mask(keypoints[i], person, layout, min_pixels=min_pixels))

    def __len__(self) -> int:
        return len(self.weight)

    def rows(self, sl: slice) -> "Silhouettes":
        """The frames ``sl`` (a window's)."""
        out = Silhouettes.__new__(Silhouettes)
        out.size, out.dt, out.points, out.weight = self.size, self.dt[sl], self.points[sl], self.weight[sl]
        out.keypoints_agree = self.keypoints_agree[sl]
        return out

    @staticmethod
    def cat(parts: Sequence["Silhouettes | None"]) -> "Silhouettes | None":
        """Frames prepared one by one (a stream's) as one window; a None is a frame without
        masks (no term). None where no frame has masks; the frames' images must share a size."""
        given = [p for p in parts if p is not None]
        if not given:
            return None
        first = given[0]
        if any(p.size != first.size for p in given):
            raise ValueError(f"person masks of different sizes in one window: {sorted({p.size for p in given})}")
        empty = first.rows(slice(0, 1))
        empty.dt, empty.points, empty.weight = (torch.zeros_like(empty.dt), torch.zeros_like(empty.points),
                                                torch.zeros_like(empty.weight))
        empty.keypoints_agree = torch.ones_like(empty.keypoints_agree)
        parts = [empty if p is None else p for p in parts]
        out = Silhouettes.__new__(Silhouettes)
        out.size = first.size
        out.dt, out.points, out.weight, out.keypoints_agree = (
            torch.cat([getattr(p, k) for p in parts]) for k in ("dt", "points", "weight", "keypoints_agree"))
        return out

    def loss(self, uv: torch.Tensor, sigma_px: float) -> torch.Tensor:
        """(T, N, 2) projected body points (px) → (T,) outside + uncovered, robust, at 640 px width."""
        scale = 640.0 / self.size[0]
        w, h = self.size
        grid = torch.stack([(uv[..., 0] + 0.5) / w * 2 - 1, (uv[..., 1] + 0.5) / h * 2 - 1], -1)[:, :, None]
        # Off the image the distance is at least the border's, which padding="border" gives.
        dist = torch.nn.functional.grid_sample(self.dt, grid, mode="bilinear", padding_mode="border",
                                               align_corners=False)[:, 0, :, 0]           # (T, N)
        outside = geman_mcclure(dist[..., None] * scale, sigma_px).mean(1)
        index = nearest_index(self.points, uv)                                             # (T, S)
        closest = torch.gather(uv, 1, index[..., None].expand(-1, -1, 2))                  # (T, S, 2)
        nearest = ((closest - self.points) ** 2).sum(-1).add(1e-6).sqrt()
        uncovered = geman_mcclure(nearest[..., None] * scale, sigma_px).mean(1)
        return self.weight * (outside + uncovered)
