"""HVOP-Net (paper Sec. 3.4, supplementary): object rotation from human motion and visible frames.

f^s: MLP(body → 128) + 2 self-attention layers, 4 heads, over all frames.
f^o: MLP(6 → 32) + 2 self-attention layers, 2 heads, attending only to visible frames.
f^comb: 4 self-attention layers, 1 head, over [f^s ‖ f^o] and all frames.
head: Linear(160 → 32), LeakyReLU, Linear(32 → 6): the object rotation in 6D.
GELU in every attention block; sinusoidal positions, since attention alone is order-blind.

One change to the paper: the head's 6D output is a correction applied to the SLERP fill
of the visible frames relative to the body's heading (``base``, ``infill.heading_fill``), and
starts at the identity. Predicting absolute
rotations directly, a 6D output that starts near the opposite of its target sits on a
saddle of Gram–Schmidt and does not turn round; with 80 training sequences the residual
form also learns much faster. The inputs are the paper's.
"""
from __future__ import annotations

import math
from pathlib import Path

import roma
import torch
from torch import nn

from vistracker_ros.training import load_network, save_network

__all__ = ["HVOPNet", "HVOP_PATH", "load_hvop"]

# Trained by `vistracker train hvop`.
HVOP_PATH = Path(__file__).with_name("data") / "hvop_anny.pt"


def _positions(length: int, dim: int, device=None) -> torch.Tensor:
    """(length, dim) sinusoidal position codes (Vaswani et al. 2017)."""
    pos = torch.arange(length, dtype=torch.float32, device=device)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32, device=device) * (-math.log(10000.0) / dim))
    out = torch.zeros(length, dim, device=device)
    out[:, 0::2] = torch.sin(pos * freq)
    out[:, 1::2] = torch.cos(pos * freq[: dim // 2])
    return out


def _encoder(dim: int, heads: int, layers: int, dropout: float) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(dim, heads, dim_feedforward=2 * dim, dropout=dropout,
                                       activation="gelu", batch_first=True)
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


class HVOPNet(nn.Module):
    """(B, T, body_dim) body features, (B, T, 6) object rotations, (B, T) visible → (B, T, 6)."""

    def __init__(self, body_dim: int, body_hidden: int = 128, object_hidden: int = 32, dropout: float = 0.1) -> None:
        super().__init__()
        self.config = dict(body_dim=body_dim, body_hidden=body_hidden, object_hidden=object_hidden, dropout=dropout)
        self.body_mlp = nn.Sequential(nn.Linear(body_dim, body_hidden), nn.GELU(), nn.Linear(body_hidden, body_hidden))
        self.body_transformer = _encoder(body_hidden, 4, 2, dropout)
        self.object_mlp = nn.Sequential(nn.Linear(6, object_hidden), nn.GELU(), nn.Linear(object_hidden, object_hidden))
        self.object_transformer = _encoder(object_hidden, 2, 2, dropout)
        self.object_heads = 2
        comb = body_hidden + object_hidden
        self.joint_transformer = _encoder(comb, 1, 4, dropout)
        self.head = nn.Sequential(nn.Linear(comb, 32), nn.LeakyReLU(0.1), nn.Linear(32, 6))
        with torch.no_grad():  # the correction starts at the identity
            self.head[-1].weight.mul_(0.01)
            self.head[-1].bias.copy_(torch.tensor([1.0, 0, 0, 1, 0, 0]))

    def forward(self, body: torch.Tensor, obj: torch.Tensor, visible: torch.Tensor,
                base: torch.Tensor) -> torch.Tensor:
        """base (B, T, 3, 3): the heading-frame SLERP fill of ``obj`` over the visible frames. Returns (B, T, 6)."""
        b, t, _ = body.shape
        hs = self.body_mlp(body)
        hs = self.body_transformer(hs + _positions(t, hs.shape[-1], body.device))
        obj = obj * visible[..., None]  # occluded frames carry no object pose
        ho = self.object_mlp(obj)
        ho = ho + _positions(t, ho.shape[-1], body.device)
        # Every frame attends to the visible frames, and to itself so a clip with none stays defined.
        blocked = ~visible[:, None, :].expand(b, t, t)
        blocked = blocked & ~torch.eye(t, dtype=torch.bool, device=body.device)
        mask = blocked.repeat_interleave(self.object_heads, dim=0)
        ho = self.object_transformer(ho, mask=mask)
        h = self.joint_transformer(torch.cat([hs, ho], dim=-1))
        correction = roma.special_gramschmidt(self.head(h).reshape(b, t, 3, 2))
        return (base @ correction)[..., :, :2].reshape(b, t, 6)

    def save(self, path: str | Path, **meta) -> None:
        save_network(self, path, **meta)


def load_hvop(path: str | Path = HVOP_PATH) -> HVOPNet:
    """The trained HVOP-Net in eval mode."""
    return load_network(HVOPNet, path, "vistracker train hvop")
