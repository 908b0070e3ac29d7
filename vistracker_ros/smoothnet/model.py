"""SmoothNet: window 64, Linear(64→512), one residual block, Linear(512→64), along time per channel.

The network sees one channel of one window at a time, a (64,) signal, and returns its
smoothed version; a sequence is smoothed by sliding the window and averaging the
overlapping outputs. Because it never mixes channels, one trained network serves any
number of channels (6D rotations, translations) and any sequence length.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import roma
import torch
from torch import nn

from vistracker_ros.training import load_network, save_network

__all__ = ["SMOOTHNET_BODY_PATH", "SMOOTHNET_OBJECT_PATH", "SmoothNet", "body_channels", "load_smoothnet",
           "smooth_body", "smooth_rotations", "smooth_sequence"]

DATA = Path(__file__).with_name("data")
# Trained by `vistracker train smoothnet --target object` and `--target body`.
SMOOTHNET_OBJECT_PATH = DATA / "smoothnet_object.pt"
SMOOTHNET_BODY_PATH = DATA / "smoothnet_body.pt"


class SmoothNet(nn.Module):
    """(B, C, window) → (B, C, window); the architecture of the SmoothNet paper with one block."""

    def __init__(self, window: int = 64, hidden: int = 512, res_hidden: int = 256, blocks: int = 1,
                 dropout: float = 0.5, residual: bool = False) -> None:
        """``residual``: output = input + network(input), so a large smooth motion (a walk of
        metres within a window) passes through and the network only learns the correction."""
        super().__init__()
        self.window, self.residual = window, residual
        self.config = dict(window=window, hidden=hidden, res_hidden=res_hidden, blocks=blocks, dropout=dropout,
                           residual=residual)
        self.encoder = nn.Sequential(nn.Linear(window, hidden), nn.LeakyReLU(0.1, inplace=True))
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.Linear(hidden, res_hidden), nn.LeakyReLU(0.1, inplace=True), nn.Dropout(dropout),
                          nn.Linear(res_hidden, hidden), nn.LeakyReLU(0.1, inplace=True), nn.Dropout(dropout))
            for _ in range(blocks))
        self.decoder = nn.Linear(hidden, window)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.encoder(x)
        for block in self.blocks:
            h = h + block(h)
        return x + self.decoder(h) if self.residual else self.decoder(h)

    def save(self, path: str | Path, **meta) -> None:
        save_network(self, path, **meta)


def load_smoothnet(path: str | Path = SMOOTHNET_OBJECT_PATH) -> SmoothNet:
    """A trained SmoothNet in eval mode."""
    return load_network(SmoothNet, path, "vistracker train smoothnet")


def _window_starts(length: int, window: int, stride: int) -> list[int]:
    starts = list(range(0, length - window + 1, stride))
    if starts[-1] != length - window:
        starts.append(length - window)  # the last window ends at the last frame
    return starts


@torch.no_grad()
def smooth_sequence(net: SmoothNet, x: np.ndarray, stride: int = 1, relative: bool = False) -> np.ndarray:
    """Smooth a (T, C) sequence along time; returns (T, C).

    Windows of ``net.window`` frames every ``stride`` frames are smoothed and the overlaps
    averaged. A sequence shorter than the window is padded by repeating its last frame.
    ``relative`` smooths each window relative to its first frame (the paper's translation
    input), so the result does not depend on where the sequence lies in space.
    """
    x = np.asarray(x, np.float32)
    length, window = len(x), net.window
    if length == 0:
        return x.copy()
    padded = np.concatenate([x, np.repeat(x[-1:], max(0, window - length), axis=0)])
    starts = _window_starts(len(padded), window, stride)
    windows = np.stack([padded[s:s + window] for s in starts])  # (N, window, C)
    offset = windows[:, :1] if relative else np.zeros_like(windows[:, :1])
    out = net(torch.from_numpy((windows - offset).transpose(0, 2, 1).copy())).numpy().transpose(0, 2, 1) + offset
    total = np.zeros_like(padded)
    count = np.zeros((len(padded), 1), np.float32)
    for s, w in zip(starts, out):
        total[s:s + window] += w
        count[s:s + window] += 1
    return (total / count)[:length]


def smooth_rotations(net: SmoothNet, rotations: np.ndarray, stride: int = 1) -> np.ndarray:
    """Smooth (T, 3, 3) rotation matrices through their 6D form; returns (T, 3, 3) rotations."""
    r = np.asarray(rotations, np.float32)
    six = r[:, :, :2].reshape(len(r), 6)
    smoothed = smooth_sequence(net, six, stride)
    return roma.special_gramschmidt(torch.from_numpy(smoothed.reshape(-1, 3, 2))).numpy().astype(np.float64)


def body_channels(params) -> tuple[np.ndarray, np.ndarray]:
    """BodyParams of T frames → (T, (J+1)·6) rotations in 6D and (T, 3) translations (m)."""
    aa = torch.cat([params.global_orient[:, None], params.body_pose], 1)
    rot = roma.rotvec_to_rotmat(aa.double())
    return rot[..., :2].reshape(len(aa), -1).numpy().astype(np.float32), params.transl.numpy().astype(np.float32)


def smooth_body(net: SmoothNet, params, stride: int = 1):
    """SMPL-T smoothing (paper supplementary): body rotations in 6D, and the translation relative
    to each window's first frame; the shape passes through. BodyParams of T frames → the same."""
    from vistracker_ros.body import BodyParams

    six, transl = body_channels(params)
    six = smooth_sequence(net, six, stride)
    transl = smooth_sequence(net, transl, stride, relative=True)
    aa = roma.rotmat_to_rotvec(roma.special_gramschmidt(torch.from_numpy(six).reshape(len(six), -1, 3, 2)))
    return BodyParams(aa[:, 0].float(), aa[:, 1:].float(), torch.from_numpy(transl), params.shape)
