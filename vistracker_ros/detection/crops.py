"""Square crops of a frame for the detector's two small networks (the facing check and the
object segmenter), and their frozen EfficientNet-Lite0 features."""
from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = ["lite_features", "square_crop", "square_warp"]


def square_warp(box: tuple[float, float, float], size: int) -> np.ndarray:
    """The 2×3 affine map of image pixels onto a size×size crop of ``box`` (centre x, y and side, px)."""
    cx, cy, side = box
    s = size / side
    return np.array([[s, 0, size / 2 - cx * s], [0, s, size / 2 - cy * s]])


def square_crop(image: np.ndarray, box: tuple[float, float, float], size: int, nearest: bool = False) -> np.ndarray:
    """(H, W[, C]) image → its (size, size[, C]) crop of ``box`` (area-averaged, or nearest for
    masks); outside the image is zero."""
    return cv2.warpAffine(np.ascontiguousarray(image), square_warp(box, size), (size, size),
                          flags=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def lite_features(encoder, crops: np.ndarray) -> list[torch.Tensor]:
    """(B, S, S, 3) uint8 RGB crops → a ``sifnet.encoder.LiteEncoder``'s (B, 40, S/8, S/8) and
    (B, 112, S/16, S/16) maps, without gradient."""
    x = torch.from_numpy(np.ascontiguousarray(crops)).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():
        return encoder(x)
