"""Training SmoothNet for object rotation on predictor-like inputs from a training split.

As in the SmoothNet paper the network learns from the noisy outputs of the stage it
follows: here per-frame object rotations corrupted like a per-frame predictor's
(``hvop.corruption``), against the ground truth; L1 on the 6D values plus L1 on their
acceleration.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.geometry.rotations import rot6d, second_difference
from vistracker_ros.hvop.corruption import corrupt_rotations
from vistracker_ros.hvop.sequences import PoseSequence
from vistracker_ros.smoothnet.model import SmoothNet
from vistracker_ros.training import TrainState, data_fingerprint, train_network

__all__ = ["SmoothNetTrainConfig", "train_body_smoothnet", "train_object_smoothnet"]


@dataclass
class SmoothNetTrainConfig:
    iterations: int = 6000
    batch: int = 64
    lr: float = 1e-3
    w_accel: float = 1.0
    seed: int = 0


def _batch(seqs: list[PoseSequence], window: int, cfg: SmoothNetTrainConfig, rng: np.random.Generator):
    xs, ys = [], []
    for _ in range(cfg.batch):
        seq = seqs[rng.integers(len(seqs))]
        s = int(rng.integers(0, len(seq) - window + 1))
        q = Rotation.random(random_state=rng).as_matrix()  # a view of the same motion from elsewhere
        gt = q @ seq.object_rot[s:s + window]
        noisy = corrupt_rotations(gt, seq.visibility[s:s + window], rng)
        xs.append(rot6d(noisy).T)
        ys.append(rot6d(gt).T)
    return torch.tensor(np.stack(xs), dtype=torch.float32), torch.tensor(np.stack(ys), dtype=torch.float32)


def _loss(pred: torch.Tensor, target: torch.Tensor, cfg: SmoothNetTrainConfig) -> torch.Tensor:
    """L1 on the values plus ``w_accel`` × L1 on their acceleration along time."""
    return (pred - target).abs().mean() + cfg.w_accel * (second_difference(pred) - second_difference(target)).abs().mean()


def train_object_smoothnet(seqs: list[PoseSequence], out: Path, cfg: SmoothNetTrainConfig,
                           checkpoint: Path | None = None) -> SmoothNet:
    """Train, resumably through ``checkpoint``, and write the weights to ``out``."""
    state = TrainState(cfg.seed)
    net = SmoothNet()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint(a for s in seqs for a in (s.object_rot, s.visibility)))

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        x, y = _batch(seqs, net.window, cfg, rng)
        return _loss(net(x), y, cfg)

    train_network(net, opt, state, loss_fn, what="smoothnet object", iterations=cfg.iterations, lr=cfg.lr,
                  report_every=200, run_config=run, checkpoint=checkpoint)
    net.save(out, trained_on=len(seqs), **asdict(cfg))
    return net


def _body_batch(pairs, window: int, batch: int, rng: np.random.Generator):
    xs, ys = [], []
    for _ in range(batch):
        pred_six, pred_t, gt_six, gt_t = pairs[rng.integers(len(pairs))]
        s = int(rng.integers(0, len(pred_six) - window + 1))
        # Translation relative to each track's own first frame of the window, as smooth_sequence
        # applies it: the net smooths the motion; an offset it cannot see stays out of its target.
        xs.append(np.concatenate([pred_six[s:s + window], pred_t[s:s + window] - pred_t[s:s + 1]], 1).T)
        ys.append(np.concatenate([gt_six[s:s + window], gt_t[s:s + window] - gt_t[s:s + 1]], 1).T)
    x = torch.tensor(np.concatenate(xs), dtype=torch.float32)
    y = torch.tensor(np.concatenate(ys), dtype=torch.float32)
    return x, y


def train_body_smoothnet(pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], out: Path,
                         cfg: SmoothNetTrainConfig, checkpoint: Path | None = None) -> SmoothNet:
    """SmoothNet for SMPL-T: ``pairs`` of (predicted 6D (T, C), predicted translation (T, 3),
    ground-truth 6D, ground-truth translation) per sequence, from the prefit on a training split."""
    state = TrainState(cfg.seed)
    net = SmoothNet(residual=True)  # translations move by metres within a window
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint(a for pair in pairs for a in pair))

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        x, y = _body_batch(pairs, net.window, max(1, cfg.batch // 8), rng)
        return _loss(net(x), y, cfg)

    train_network(net, opt, state, loss_fn, what="smoothnet body", iterations=cfg.iterations, lr=cfg.lr,
                  report_every=200, run_config=run, checkpoint=checkpoint)
    net.save(out, trained_on=len(pairs), **asdict(cfg))
    return net
