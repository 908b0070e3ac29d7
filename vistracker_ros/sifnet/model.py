"""SIF-Net (paper Sec. 3.3): the SMPL-T conditioned interaction field.

Per query point p (camera frame, metres) the network reads
  - pixel-aligned image features: the encoder's stride-8 and stride-16 maps (each reduced to
    ``width // 2`` channels by a learned 1×1 convolution) and the two masks, sampled at p's
    projection into the crop;
  - triplane features (with ``conditioning``): one small CNN shared by the three SMPL-T
    silhouettes, sampled at p's orthographic projections around the body centre c;
  - p − c (without conditioning only its depth z − c_z, as CHORE's depth reference),
  - (with ``floor``) p's height above the floor under the SMPL-T bodies and whether that floor
    is known (sifnet/floor.py: the depth cue of an object standing beside the person),
and decodes them (an MLP) to the unsigned distances to the human and the object (metres),
logits of the 14 body parts, the object rotation (3×3, camera frame, projected to SO(3)
afterwards), the object centre relative to c (metres; the network predicts the vector
from p to it and adds p − c) and the object's visibility.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from vistracker_ros.body import PART_NAMES
from vistracker_ros.sifnet.encoder import create_encoder
from vistracker_ros.sifnet.inputs import CROP, image_coords, triplane_coords
from vistracker_ros.training import load_network, save_network

__all__ = ["SIFNET_ABLATION_PATH", "SIFNET_PATH", "FrameFeatures", "SIFNet", "load_sifnet"]

SIFNET_PATH = Path(__file__).parent / "data" / "sifnet_anny.pt"
SIFNET_ABLATION_PATH = Path(__file__).parent / "data" / "sifnet_anny_no_smplt.pt"   # without SMPL-T conditioning
NUM_PARTS = len(PART_NAMES)
_FROZEN = "encoder."   # the state-dict prefix of a frozen encoder, whose weights ship in its wheel
_HEADS = {"udf_h": 1, "udf_o": 1, "parts": NUM_PARTS, "rotation": 9, "centre": 3, "visibility": 1}


@dataclass
class FrameFeatures:
    """What the network keeps of a batch of B frames to answer point queries.

    image: feature maps [(B, C, h, w), ...]; masks (B, 2, h, w) person, object; triplane
    (B, 3, C_t, h_t, w_t) or None; k (B, 4) fx, fy, cx, cy; crop (B, 3) x0, y0, size in pixels;
    centre (B, 3) the body centre, metres; context (B, C_g) or None, the frame's global features."""

    image: list[torch.Tensor]
    masks: torch.Tensor
    triplane: torch.Tensor | None
    k: torch.Tensor
    crop: torch.Tensor
    centre: torch.Tensor
    context: torch.Tensor | None = None
    floor: torch.Tensor | None = None


NO_FLOOR = (0.0, 0.0, 0.0, 0.0, 0.0)   # FrameFeatures.floor of a frame whose floor is not known
FLOOR_RANGE = (-0.5, 2.5)              # metres: the heights above the floor a point is told (clamped)


class SIFNet(nn.Module):
    def __init__(self, encoder: str = "lite0", conditioning: bool = True, width: int = 128, triplane_channels: int = 16,
                 crop: int = CROP, context: bool = False, floor: bool = False) -> None:
        super().__init__()
        self.config = {"encoder": encoder, "conditioning": conditioning, "width": width,
                       "triplane_channels": triplane_channels, "crop": crop, "context": context, "floor": floor}
        self.encoder = create_encoder(encoder, crop)
        half = width // 2
        self.reduce = nn.ModuleList([nn.Conv2d(c, half, 1) for c in self.encoder.channels])
        self.conditioning = conditioning
        point_dim = 2 * half + 2
        # Global context: each reduced map averaged over the object mask and over the person mask,
        # so that every point also sees the whole object (its pose is one per frame).
        self.context = nn.Sequential(nn.Linear(4 * half, half), nn.ReLU(inplace=True)) if context else None
        point_dim += half if context else 0
        if conditioning:
            c = triplane_channels
            self.triplane = nn.Sequential(
                nn.Conv2d(1, c, 4, 2, 1), nn.ReLU(inplace=True), nn.Conv2d(c, c, 3, 1, 1), nn.ReLU(inplace=True),
                nn.Conv2d(c, c, 3, 1, 1))
            point_dim += 3 * c + 3
        else:
            point_dim += 1
        self.floor = floor
        point_dim += 2 if floor else 0
        self.decoder = nn.Sequential(nn.Linear(point_dim, width), nn.ReLU(inplace=True),
                                     nn.Linear(width, width), nn.ReLU(inplace=True),
                                     nn.Linear(width, width), nn.ReLU(inplace=True))
        self.heads = nn.Linear(width, sum(_HEADS.values()))

    # --- per frame ----------------------------------------------------------------------
    def encode_image(self, crop: torch.Tensor) -> list[torch.Tensor]:
        """(B, 5, H, W) crops → the encoder's raw maps (what training caches for a frozen encoder)."""
        return self.encoder(crop[:, :3] if self.encoder.frozen else crop)

    def frame_features(self, image_maps: list[torch.Tensor], masks: torch.Tensor, triplane: torch.Tensor | None,
                       k: torch.Tensor, crop: torch.Tensor, centre: torch.Tensor,
                       floor: torch.Tensor | None = None) -> FrameFeatures:
        """image_maps from ``encode_image``; masks (B, 2, h, w); triplane (B, 3, R, R) silhouettes;
        floor (B, 5) as ``FrameFeatures.floor`` (None: not known in any frame)."""
        maps = [reduce(m.float()) for reduce, m in zip(self.reduce, image_maps)]
        masks = masks.float()
        context = None
        if self.context is not None:
            pooled = []
            for m in maps:
                w = F.adaptive_avg_pool2d(masks, m.shape[-2:])                       # (B, 2, h, w)
                pooled.append(torch.einsum("bchw,bkhw->bkc", m, w) / w.sum((-1, -2))[..., None].clamp(min=1e-3))
            context = self.context(torch.cat(pooled, 1).flatten(1))
        tri = None
        if self.conditioning:
            b, _, r, _ = triplane.shape
            tri = self.triplane(triplane.reshape(b * 3, 1, r, r).float())
            tri = tri.reshape(b, 3, *tri.shape[1:])
        if self.floor and floor is None:
            floor = centre.new_tensor(NO_FLOOR).expand(len(centre), 5)
        return FrameFeatures(maps, masks, tri, k, crop, centre, context, floor if self.floor else None)

    # --- per point ----------------------------------------------------------------------
    def query(self, feats: FrameFeatures, points: torch.Tensor) -> dict[str, torch.Tensor]:
        """points (B, N, 3) camera frame, metres → udf_h, udf_o (B, N) metres; parts (B, N, 14)
        logits; rotation (B, N, 3, 3) unprojected; centre (B, N, 3) metres from the body centre;
        visibility (B, N)."""
        grid = image_coords(points, feats.k, feats.crop)[:, :, None]               # (B, N, 1, 2)
        sampled = [F.grid_sample(m, grid, align_corners=False)[..., 0] for m in feats.image]
        sampled.append(F.grid_sample(feats.masks, grid, align_corners=False)[..., 0])
        rel = points - feats.centre[:, None]
        if self.conditioning:
            b, _, c, h, w = feats.triplane.shape
            tgrid = triplane_coords(rel).permute(1, 0, 2, 3).reshape(b * 3, -1, 1, 2)
            tf = F.grid_sample(feats.triplane.reshape(b * 3, c, h, w), tgrid, align_corners=False)[..., 0]
            sampled.append(tf.reshape(b, 3 * c, -1))
            sampled.append(rel.transpose(1, 2))
        else:
            sampled.append(rel[..., 2:3].transpose(1, 2))
        if feats.floor is not None:
            known = feats.floor[:, 4:5]                                                   # (B, 1)
            height = (points @ feats.floor[:, :3, None])[..., 0] - feats.floor[:, 3:4]   # (B, N)
            sampled.append(torch.stack([height.clamp(*FLOOR_RANGE) * known, known.expand_as(height)], 1))
        if feats.context is not None:
            sampled.append(feats.context[:, :, None].expand(-1, -1, points.shape[1]))
        x = self.heads(self.decoder(torch.cat(sampled, 1).transpose(1, 2)))
        out = dict(zip(_HEADS, torch.split(x, list(_HEADS.values()), dim=-1)))
        out["udf_h"], out["udf_o"] = out["udf_h"][..., 0], out["udf_o"][..., 0]
        # The head gives the vector from the point to the object centre (bounded by the object's
        # size, which a point's local features tell); the centre relative to the body centre is
        # the point's own offset plus it.
        out["centre"] = rel + out["centre"]
        out["rotation"] = out["rotation"].reshape(*x.shape[:2], 3, 3)
        out["visibility"] = out["visibility"][..., 0]
        return out

    def save(self, path: str | Path, **meta) -> None:
        # The frozen encoder's weights come from its wheel; only what was trained is written.
        save_network(self, path, frozen=_FROZEN if self.encoder.frozen else None, **meta)


def load_sifnet(path: str | Path = SIFNET_PATH) -> SIFNet:
    """The SIF-Net written by ``SIFNet.save``, in eval mode."""
    return load_network(SIFNet, path, "vistracker train sifnet", frozen=_FROZEN)
