"""What one frame gives the joint optimisation: SIF-Net's predictions and the masks, in the
forms the terms read (point sets, distance transforms), computed once per frame."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vistracker_ros.geometry import CameraIntrinsics

__all__ = ["FrameEvidence", "MaskEvidence", "SILHOUETTE_WIDTH", "load_evidence", "save_evidence"]

# The masks' distance transforms are taken at this width (pixels): a quarter of 640, as fine as
# the silhouette term resolves and 16× less memory per frame than the full image.
SILHOUETTE_WIDTH = 160
COVERAGE_SAMPLES = 100


@dataclass
class MaskEvidence:
    """The object mask as the occlusion-aware silhouette term reads it.

    outside (h, w) float32: the signed distance, in pixels of the original image, from each
    pixel to the edge of the object's and the person's pixels together, negative inside (a
    projected object point there costs nothing: the person may hide the object); scale: the
    transform's pixels per image pixel;
    coverage (K, 2) float32: object-mask pixels (x, y) of the original image, that the projected
    object must cover; area: the object mask's pixels; centre (2,): their mean (x, y)."""

    outside: np.ndarray
    scale: float
    coverage: np.ndarray
    area: float
    centre: np.ndarray

    @staticmethod
    def of(object_mask: np.ndarray | None, person_mask: np.ndarray | None, seed: int = 0) -> "MaskEvidence | None":
        """object_mask, person_mask (H, W) bool; None where there is no object mask or it is empty
        (the silhouette term is then off for the frame)."""
        if object_mask is None or not object_mask.any():
            return None
        h, w = object_mask.shape
        scale = min(1.0, SILHOUETTE_WIDTH / w)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        allowed = (object_mask if person_mask is None else (object_mask | person_mask)).astype(np.float32)
        # Signed, then averaged down: the silhouette term samples it bilinearly and counts its
        # positive part, and a signed distance is linear across the mask's edge, so the edge
        # stays where it is. An unsigned one is zero up to the last allowed pixel's centre: at
        # this size half a small pixel (2 image pixels) inside the edge, which paid the
        # template for shrinking and put a suitcase 3.2 m away 14 cm too far. Taken at twice
        # the term's width: at the full image's the two transforms cost 10 ms a frame.
        fine = min(1.0, 2 * scale)
        if fine < 1.0:
            allowed = cv2.resize(allowed, (round(w * fine), round(h * fine)), interpolation=cv2.INTER_AREA)
        inside = (allowed >= 0.5).astype(np.uint8)
        # distanceTransform measures to the nearest zero pixel; pixels' centres lie half a pixel
        # from the edge on either side.
        out_d = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        in_d = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        signed = np.where(inside > 0, 0.5 - in_d, out_d - 0.5) / fine
        outside = cv2.resize(signed, size, interpolation=cv2.INTER_AREA)
        ys, xs = np.nonzero(object_mask)
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(xs), size=min(COVERAGE_SAMPLES, len(xs)), replace=False)
        coverage = np.stack([xs[pick], ys[pick]], 1).astype(np.float32) + 0.5
        centre = np.array([xs.mean(), ys.mean()], np.float32) + 0.5
        return MaskEvidence(outside.astype(np.float32), scale, coverage, float(len(xs)), centre)


@dataclass
class FrameEvidence:
    """One frame's inputs to the joint optimisation, camera frame, metres.

    visibility: SIF-Net's predicted visibility in [0, 1];
    object_points (M, 3): SIF-Net's points on the object surface, with their predicted human
    distance object_udf_h (M,) and body part object_parts (M,);
    body_vertices (V, 3): the SMPL-T body the prediction was conditioned on, with each vertex's
    predicted distance to the object body_udf_o (V,) and its part body_parts (V,);
    mask: the object mask's evidence (None: no mask, the silhouette term is off for the frame);
    intrinsics: the camera;
    body_surface (V, 3): the body's vertices moved onto SIF-Net's human surface, where the
    prediction computed it (``SifNetPredictor.human_steps``), else None.
    SIF-Net's points live in the conditioning body's world: a body fitted s times too large
    and too far gives points s times farther too (monocular scale)."""

    visibility: float
    object_points: np.ndarray
    object_udf_h: np.ndarray
    object_parts: np.ndarray
    body_vertices: np.ndarray
    body_udf_o: np.ndarray
    body_parts: np.ndarray
    mask: MaskEvidence | None
    intrinsics: CameraIntrinsics
    body_surface: np.ndarray | None = None

    @staticmethod
    def of(output, body_parts: np.ndarray, object_mask: np.ndarray | None, person_mask: np.ndarray | None,
           intrinsics: CameraIntrinsics, seed: int = 0) -> "FrameEvidence":
        """From a ``sifnet.SifNetOutput`` and the frame's masks ((H, W) bool)."""
        return FrameEvidence(float(output.visibility), np.asarray(output.object_points, np.float32),
                             np.asarray(output.object_udf_h, np.float32), np.asarray(output.object_parts, np.int64),
                             np.asarray(output.human_points, np.float32), np.asarray(output.human_udf_o, np.float32),
                             np.asarray(body_parts, np.int64), MaskEvidence.of(object_mask, person_mask, seed),
                             intrinsics, None if output.human_surface is None
                             else np.asarray(output.human_surface, np.float32))


_POINT_KEYS = ("object_points", "object_udf_h", "object_parts")
_BODY_KEYS = ("body_vertices", "body_udf_o", "body_parts")


def save_evidence(path, evidence: list[FrameEvidence | None]) -> None:
    """SIF-Net's side of a sequence's evidence (not the masks, which the sequence keeps) in one
    .npz: the per-frame arrays concatenated, with their offsets; None frames have visibility −1."""
    arrays: dict[str, np.ndarray] = {"visibility": np.array([-1.0 if e is None else e.visibility for e in evidence])}
    for keys, sizes in ((_POINT_KEYS, "object_counts"), (_BODY_KEYS, "body_counts")):
        counts = [0 if e is None else len(getattr(e, keys[0])) for e in evidence]
        arrays[sizes] = np.asarray(counts, np.int64)
        for key in keys:
            parts = [getattr(e, key) for e in evidence if e is not None]
            arrays[key] = np.concatenate(parts) if parts else np.zeros((0,))
    surfaces = [e.body_surface for e in evidence if e is not None]
    if surfaces and all(s is not None for s in surfaces):   # kept only where every frame has one
        arrays["body_surface"] = np.concatenate(surfaces)
    np.savez_compressed(path, **arrays)


def load_evidence(path, intrinsics: CameraIntrinsics, masks=None, seed: int = 0) -> list[FrameEvidence | None]:
    """What ``save_evidence`` wrote; ``masks(i)`` → (object mask, person mask) of frame i (either
    may be None); without ``masks``, or with no object mask, the silhouette term is off."""
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    out: list[FrameEvidence | None] = []
    starts = {name: np.concatenate([[0], np.cumsum(d[name])]) for name in ("object_counts", "body_counts")}
    for i, vis in enumerate(d["visibility"]):
        if vis < 0:
            out.append(None)
            continue
        o = slice(starts["object_counts"][i], starts["object_counts"][i + 1])
        b = slice(starts["body_counts"][i], starts["body_counts"][i + 1])
        mask = None if masks is None else MaskEvidence.of(*masks(i), seed)
        surface = d["body_surface"][b].reshape(-1, 3).astype(np.float32) if "body_surface" in d else None
        out.append(FrameEvidence(float(vis), d["object_points"][o].reshape(-1, 3).astype(np.float32),
                                 d["object_udf_h"][o].astype(np.float32), d["object_parts"][o].astype(np.int64),
                                 d["body_vertices"][b].reshape(-1, 3).astype(np.float32),
                                 d["body_udf_o"][b].astype(np.float32), d["body_parts"][b].astype(np.int64),
                                 mask, intrinsics, surface))
    return out
