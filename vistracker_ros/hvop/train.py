"""Training HVOP-Net on a training split's pose sequences (paper supplementary).

Each sample is a clip of up to 180 frames seen from a random direction. The object pose
is zeroed where the object is occluded (visibility < 0.5) and for 1–3 random contiguous
runs of 10–120 frames; half the clips start with a visible 30-frame prefix, as the
autoregressive inference gives them. Visible inputs carry predictor-like noise and half
the clips get noisy body poses, like SMPL-T's. Loss: L1 on the 6D rotation plus
0.1 × L1 on its acceleration.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.geometry.rotations import from_rot6d, rot6d, second_difference
from vistracker_ros.hvop.corruption import corrupt_rotations
from vistracker_ros.hvop.infill import body_frame_fill
from vistracker_ros.hvop.model import HVOPNet
from vistracker_ros.hvop.sequences import PoseSequence, body_features
from vistracker_ros.training import TrainState, data_fingerprint, train_network

__all__ = ["HvopTrainConfig", "sample_clips", "train_hvop"]


@dataclass
class HvopTrainConfig:
    iterations: int = 5000
    batch: int = 8
    clip: int = 180
    prefix: int = 30
    lr: float = 5e-4
    w_accel: float = 0.1
    # Visible frames keep their input at inference, so their loss counts for less.
    w_visible: float = 0.3
    drop_min: int = 10
    drop_max: int = 120
    validate_every: int = 500
    seed: int = 0


def _view(rng: np.random.Generator) -> np.ndarray:
    """A random camera direction: any yaw about the camera's y axis, ±17° of pitch."""
    return Rotation.from_euler("xy", [rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)]).as_matrix()


def sample_clips(seqs: list[PoseSequence], cfg: HvopTrainConfig, rng: np.random.Generator):
    """A training batch: body (B, L, D), object input (B, L, 6), visible (B, L), target (B, L, 6) and
    the body-frame SLERP fill (B, L, 3, 3) the network corrects."""
    length = cfg.clip if rng.random() < 0.75 else int(rng.integers(60, cfg.clip))
    bodies, objs, visibles, targets, bases = [], [], [], [], []
    for _ in range(cfg.batch):
        seq = seqs[rng.integers(len(seqs))]
        n = min(length, len(seq))
        s = int(rng.integers(0, len(seq) - n + 1))
        q = _view(rng)
        body_rot = seq.body_rot[s:s + n].copy()
        body_rot[:, 0] = q @ body_rot[:, 0]
        transl = seq.body_transl[s:s + n] @ q.T
        if rng.random() < 0.5:  # SMPL-T-like body: jittered joints, scaled and noisy translation
            jitter = Rotation.from_rotvec(rng.normal(0, rng.uniform(0.02, 0.1), (n * body_rot.shape[1], 3)))
            body_rot = body_rot @ jitter.as_matrix().reshape(n, -1, 3, 3).astype(np.float32)
            transl = (transl - transl[:1]) * rng.uniform(0.8, 1.2) + transl[:1] + rng.normal(0, 0.02, transl.shape)
        gt = q @ seq.object_rot[s:s + n]
        vis = seq.visibility[s:s + n]
        visible = vis >= 0.5
        for _ in range(int(rng.integers(1, 4))):
            run = int(rng.integers(cfg.drop_min, cfg.drop_max + 1))
            start = int(rng.integers(-run // 2, n))
            visible[max(start, 0):max(start + run, 0)] = False
        obj = corrupt_rotations(gt, vis, rng, scale=rng.uniform(0.0, 0.6), wrong=False)
        if rng.random() < 0.5:
            visible[:cfg.prefix] = True
            obj[:cfg.prefix] = gt[:cfg.prefix]
        bodies.append(body_features(body_rot, transl.astype(np.float32)))
        bases.append(body_frame_fill(obj, body_rot[:, 0], visible))
        objs.append(rot6d(obj))
        visibles.append(visible)
        targets.append(rot6d(gt))
    as_t = lambda a: torch.tensor(np.stack(a), dtype=torch.float32)  # noqa: E731
    return torch.stack(bodies), as_t(objs), torch.tensor(np.stack(visibles)), as_t(targets), as_t(bases)


def _loss(pred6: torch.Tensor, target: torch.Tensor, visible: torch.Tensor, cfg: HvopTrainConfig) -> torch.Tensor:
    pred = from_rot6d(pred6)[..., :, :2].reshape(pred6.shape)
    weight = torch.where(visible, cfg.w_visible, 1.0)[..., None]
    pose = ((pred - target).abs() * weight).sum() / (weight.sum() * 6)
    return pose + cfg.w_accel * (second_difference(pred, 1) - second_difference(target, 1)).abs().mean()


def train_hvop(seqs: list[PoseSequence], out: Path, cfg: HvopTrainConfig, checkpoint: Path | None = None,
               validate=None) -> HVOPNet:
    """Train, resumably through ``checkpoint``; ``validate(net) -> error`` picks the weights written
    to ``out`` (the best seen), else the last ones are written."""
    state = TrainState(cfg.seed)
    body_dim = body_features(seqs[0].body_rot[:1], seqs[0].body_transl[:1]).shape[-1]
    net = HVOPNet(body_dim)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint(
        a for s in seqs for a in (s.body_rot, s.body_transl, s.object_rot, s.visibility)))

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        body, obj, visible, target, base = sample_clips(seqs, cfg, rng)
        return _loss(net(body, obj, visible, base), target, visible, cfg)

    train_network(net, opt, state, loss_fn, what="hvop", iterations=cfg.iterations, lr=cfg.lr,
                  report_every=cfg.validate_every, run_config=run, checkpoint=checkpoint, warmup=500, clip_grad=1.0,
                  validate=None if validate is None else (lambda: {"val": float(validate(net))}),
                  on_best=lambda step, err: net.save(out, step=step, val=err, trained_on=len(seqs), **asdict(cfg)))
    if validate is None:
        net.save(out, step=state.step, trained_on=len(seqs), **asdict(cfg))
    from vistracker_ros.hvop.model import load_hvop
    return load_hvop(out)
