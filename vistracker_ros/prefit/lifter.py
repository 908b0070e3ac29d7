"""A learned per-frame initialiser for the prefit, standing in for FrankMocap: 2D keypoints → body.

An MLP reads one frame's detected keypoints, normalised for where the person stands in
the image and how large they appear, and predicts the camera-frame global orientation
and joint rotations (6D) and the shape. It is trained on the data engine's training split
(the noisy detections against the ground-truth bodies) by `vistracker train lifter`; the
prefit's optimisation then places the body in depth and refines it against the keypoints.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import roma
import torch
from torch import nn

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.training import (Progress, TrainState, data_fingerprint, load_checkpoint, load_network,
                                     save_checkpoint, save_network)

__all__ = ["LIFTER_PATH", "KeypointLifter", "LifterTrainConfig", "keypoint_features", "load_lifter", "train_lifter"]

LIFTER_PATH = Path(__file__).with_name("data") / "lifter_anny_body25.pt"
MIN_CONFIDENCE = 0.2


def keypoint_features(keypoints: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """(T, K, 3) pixel keypoints with confidence → (T, 3K + 3) lifter input.

    Keypoints below MIN_CONFIDENCE count as missing (zero). The rest are centred on their
    mean and divided by their RMS spread; appended are the centre's viewing ray (x, y over
    focal length), which sets how the camera sees the body's orientation, and the log of the
    spread over the focal length, a cue for size and distance.
    """
    kp = np.asarray(keypoints, np.float64)
    conf = np.where(kp[..., 2] >= MIN_CONFIDENCE, kp[..., 2], 0.0)
    w = conf > 0
    n = np.maximum(w.sum(1, keepdims=True), 1)
    centre = (kp[..., :2] * w[..., None]).sum(1) / n
    spread = np.sqrt((((kp[..., :2] - centre[:, None]) ** 2).sum(-1) * w).sum(1, keepdims=True) / n)
    spread = np.maximum(spread, 1.0)
    xy = (kp[..., :2] - centre[:, None]) / spread[..., None] * w[..., None]
    ray = np.stack([(centre[:, 0] - k.cx) / k.fx, (centre[:, 1] - k.cy) / k.fy], 1)
    size = np.log(spread / k.fy)
    return np.concatenate([xy.reshape(len(kp), -1), conf, ray, size], 1).astype(np.float32)


class KeypointLifter(nn.Module):
    """(B, 3K + 3) features → global orientation (B, 3, 3), joint rotations (B, J, 3, 3), shape (B, S)."""

    def __init__(self, in_dim: int, joints: int, shape_dim: int, hidden: int = 512, blocks: int = 2,
                 dropout: float = 0.1) -> None:
        super().__init__()
        self.config = dict(in_dim=in_dim, joints=joints, shape_dim=shape_dim, hidden=hidden, blocks=blocks,
                           dropout=dropout)
        self.joints, self.shape_dim = joints, shape_dim
        self.inp = nn.Sequential(nn.Linear(in_dim, hidden), nn.LeakyReLU(0.1))
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.Linear(hidden, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.1), nn.Dropout(dropout),
                          nn.Linear(hidden, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.1), nn.Dropout(dropout))
            for _ in range(blocks))
        self.out = nn.Linear(hidden, (joints + 1) * 6 + shape_dim)
        # Start at the upright body in the camera frame and the rest pose: a 6D output that starts
        # near the opposite of its target sits on a saddle of Gram–Schmidt and never turns round.
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            upright, rest = torch.tensor([1.0, 0, 0, -1, 0, 0]), torch.tensor([1.0, 0, 0, 1, 0, 0])
            self.out.bias.zero_()
            self.out.bias[:6] = upright
            self.out.bias[6:(joints + 1) * 6] = rest.repeat(joints)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        h = self.inp(x)
        for block in self.blocks:
            h = h + block(h)
        y = self.out(h)
        rot = roma.special_gramschmidt(y[:, :(self.joints + 1) * 6].reshape(-1, self.joints + 1, 3, 2))
        return rot[:, 0], rot[:, 1:], torch.sigmoid(y[:, (self.joints + 1) * 6:])

    def save(self, path: str | Path, **meta) -> None:
        save_network(self, path, **meta)


def load_lifter(path: str | Path = LIFTER_PATH) -> KeypointLifter:
    """The trained keypoint lifter in eval mode."""
    return load_network(KeypointLifter, path, "vistracker train lifter")


@dataclass
class LifterTrainConfig:
    iterations: int = 12000
    batch: int = 256
    lr: float = 1e-3
    w_shape: float = 1.0
    validate_every: int = 1000
    seed: int = 0


def _targets(bodies: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    aa = np.concatenate([bodies["global_orient"][:, None], bodies["body_pose"]], 1)
    rot = roma.rotvec_to_rotmat(torch.as_tensor(aa, dtype=torch.float32))
    return rot, torch.as_tensor(bodies["shape"], dtype=torch.float32)


def _loss(net: KeypointLifter, x: torch.Tensor, rot: torch.Tensor, shape: torch.Tensor, cfg: LifterTrainConfig):
    orient, pose, pred_shape = net(x)
    pred = torch.cat([orient[:, None], pose], 1)
    # L1 on the matrix entries; the root counts as much as all joints together.
    per_joint = (pred - rot).abs().sum((-2, -1))
    loss = per_joint[:, 0].mean() + per_joint[:, 1:].mean() + cfg.w_shape * (pred_shape - shape).abs().mean()
    return loss, pred


def train_lifter(train: tuple[np.ndarray, dict], val: tuple[np.ndarray, dict] | None, out: Path,
                 cfg: LifterTrainConfig, checkpoint: Path | None = None) -> KeypointLifter:
    """``train``/``val``: (features (N, F), ground-truth body arrays of N frames). Keeps the weights
    with the lowest validation loss (the last ones without validation)."""
    x, bodies = train
    rot, shape = _targets(bodies)
    x = torch.as_tensor(x)
    state = TrainState(cfg.seed)
    net = KeypointLifter(x.shape[1], rot.shape[1] - 1, shape.shape[1])
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint([x.numpy(), rot.numpy(), shape.numpy()]))
    if checkpoint is not None and load_checkpoint(checkpoint, net, opt, state, run):
        print(f"resumed from {checkpoint} at step {state.step}")
    if val is not None:
        xv = torch.as_tensor(val[0])
        rv, sv = _targets(val[1])
    progress = Progress(cfg.iterations, "lifter", state.step)
    running = []
    while state.step < cfg.iterations:
        net.train()
        for g in opt.param_groups:
            g["lr"] = cfg.lr * 0.5 * (1 + np.cos(np.pi * state.step / cfg.iterations))
        idx = torch.as_tensor(state.rng.integers(0, len(x), cfg.batch))
        loss, _ = _loss(net, x[idx], rot[idx], shape[idx], cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        state.step += 1
        running.append(loss.item())
        if state.step % cfg.validate_every == 0 or state.step == cfg.iterations:
            metrics = {"loss": float(np.mean(running))}
            running = []
            if val is not None:
                net.eval()
                with torch.no_grad():
                    vloss, pred = _loss(net, xv, rv, sv, cfg)
                    angle = torch.rad2deg(roma.rotmat_geodesic_distance(pred, rv))
                metrics["val"] = vloss.item()
                metrics["val_root_deg"] = angle[:, 0].mean().item()
                metrics["val_joint_deg"] = angle[:, 1:].mean().item()
                if vloss.item() < state.best:
                    state.best = vloss.item()
                    net.save(out, step=state.step, val=state.best, **asdict(cfg))
            progress.report(state.step, **metrics)
            if checkpoint is not None:
                save_checkpoint(checkpoint, net, opt, state, run)
    if val is None:
        net.eval()
        net.save(out, step=state.step, **asdict(cfg))
    return load_lifter(out)


def load_lifter_data(folder: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Features of every frame's detections and the matching ground-truth bodies of a split folder."""
    from vistracker_ros.data.behave import BehaveSequence

    roots = sorted(p.parent for p in Path(folder).glob("*/gt.json"))
    if not roots:
        raise FileNotFoundError(f"{folder}: no sequence folders with gt.json")
    feats, bodies = [], []
    for n, root in enumerate(roots, 1):
        seq = BehaveSequence(root)
        gt = seq.ground_truth()
        by_name = {f.name: f for f in gt.frames if f.valid and f.body is not None}
        keep = [i for i, name in enumerate(seq.frames) if name in by_name]
        feats.append(keypoint_features(seq.keypoints()[keep], seq.intrinsics))
        bodies.append(gt.stacked_body([by_name[seq.frames[i]] for i in keep]))
        print(f"\r[{n}/{len(roots)}] {root.name}", end="", flush=True)
    print()
    return np.concatenate(feats), {k: np.concatenate([b[k] for b in bodies]) for k in bodies[0]}
