"""Training HVOP-Net on a training split's pose sequences (paper supplementary).

Each sample is a clip of up to 180 frames seen from a random direction. The object pose
is zeroed where the object is occluded (visibility < 0.5) and for 1–3 random contiguous
runs of 10–120 frames; half the clips start with a visible 30-frame prefix, as the
autoregressive inference gives them. Visible inputs carry predictor-like noise and half
the clips get noisy body poses, like SMPL-T's. A symmetric template's inputs are made one
continuous motion within its class, as at inference (``Symmetry.continuous``). Loss: L1 on
the rotation plus 0.1 × L1 on its acceleration, both symmetry-aware: against the member of
the true rotation's class (one for the whole clip) nearest the prediction, and for an axial
template only where its axis points (``Symmetry.equivalents``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from vistracker_ros.geometry.rotations import from_rot6d, rot6d, second_difference
from vistracker_ros.hvop.corruption import corrupt_rotations
from vistracker_ros.hvop.infill import heading_fill
from vistracker_ros.hvop.model import HVOPNet
from vistracker_ros.hvop.sequences import PoseSequence, body_features
from vistracker_ros.objects import Symmetry, load_template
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


def sample_clips(seqs: list[PoseSequence], cfg: HvopTrainConfig, rng: np.random.Generator,
                 symmetries: list[Symmetry] | None = None):
    """A training batch: body (B, L, D), object input (B, L, 6), visible (B, L), target (B, L, 3, 3),
    the heading-frame SLERP fill (B, L, 3, 3) the network corrects, and each clip's template
    symmetry as the loss treats it: G (B, 8, 3, 3), M (B, 3, 3) (``Symmetry.equivalents``).
    symmetries: one per sequence (default: none)."""
    length = cfg.clip if rng.random() < 0.75 else int(rng.integers(60, cfg.clip))
    bodies, objs, visibles, targets, bases, sym_g, sym_m = [], [], [], [], [], [], []
    for _ in range(cfg.batch):
        k = rng.integers(len(seqs))
        seq, symmetry = seqs[k], (symmetries[k] if symmetries is not None else Symmetry.none())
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
        obj = symmetry.continuous(obj, visible)
        g, m = symmetry.equivalents()
        sym_g.append(g)
        sym_m.append(m)
        bodies.append(body_features(body_rot, transl.astype(np.float32)))
        bases.append(heading_fill(obj, body_rot[:, 0], visible))
        objs.append(rot6d(obj))
        visibles.append(visible)
        targets.append(gt)
    as_t = lambda a: torch.tensor(np.stack(a), dtype=torch.float32)  # noqa: E731
    return (torch.stack(bodies), as_t(objs), torch.tensor(np.stack(visibles)), as_t(targets), as_t(bases),
            as_t(sym_g), as_t(sym_m))


def _loss(pred6: torch.Tensor, target: torch.Tensor, visible: torch.Tensor, sym_g: torch.Tensor,
          sym_m: torch.Tensor, cfg: HvopTrainConfig) -> torch.Tensor:
    """pred6 (B, L, 6); target (B, L, 3, 3); visible (B, L); sym_g (B, G, 3, 3), sym_m (B, 3, 3)."""
    pred = from_rot6d(pred6)                                                     # (B, L, 3, 3)
    members = target[:, None] @ sym_g[:, :, None]                                # (B, G, L, 3, 3)
    m = sym_m[:, None, None]
    weight = torch.where(visible, cfg.w_visible, 1.0)                            # (B, L)
    # L1 per clip and member, per entry of the columns M keeps (tr M of the three count).
    per_entry = 3 * torch.diagonal(sym_m, dim1=-2, dim2=-1).sum(-1).clamp_min(1e-6)  # (B,)
    err = ((pred[:, None] - members) @ m).abs().sum((-1, -2))                    # (B, G, L)
    pose = (err * weight[:, None]).sum(-1) / (weight.sum(-1) * per_entry)[:, None]
    pose, best = pose.min(1)
    chosen = members[torch.arange(len(best)), best]                              # (B, L, 3, 3)
    accel = (second_difference(pred @ sym_m[:, None], 1) - second_difference(chosen @ sym_m[:, None], 1)).abs()
    return pose.mean() + cfg.w_accel * (accel.sum((-1, -2)) / per_entry[:, None]).mean()


def train_hvop(seqs: list[PoseSequence], out: Path, cfg: HvopTrainConfig, checkpoint: Path | None = None,
               validate=None) -> HVOPNet:
    """Train, resumably through ``checkpoint``; ``validate(net) -> error`` picks the weights written
    to ``out`` (the best seen), else the last ones are written."""
    state = TrainState(cfg.seed)
    body_dim = body_features(seqs[0].body_rot[:1], seqs[0].body_transl[:1]).shape[-1]
    net = HVOPNet(body_dim)
    symmetries = [load_template(s.category).symmetry for s in seqs]
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint(
        a for s in seqs for a in (s.body_rot, s.body_transl, s.object_rot, s.visibility)))

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        body, obj, visible, target, base, sym_g, sym_m = sample_clips(seqs, cfg, rng, symmetries)
        return _loss(net(body, obj, visible, base), target, visible, sym_g, sym_m, cfg)

    train_network(net, opt, state, loss_fn, what="hvop", iterations=cfg.iterations, lr=cfg.lr,
                  report_every=cfg.validate_every, run_config=run, checkpoint=checkpoint, warmup=500, clip_grad=1.0,
                  validate=None if validate is None else (lambda: {"val": float(validate(net))}),
                  on_best=lambda step, err: net.save(out, step=step, val=err, trained_on=len(seqs), **asdict(cfg)))
    if validate is None:
        net.save(out, step=state.step, trained_on=len(seqs), **asdict(cfg))
    from vistracker_ros.hvop.model import load_hvop
    return load_hvop(out)
