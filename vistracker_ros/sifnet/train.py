"""Training SIF-Net on precomputed frames (sifnet.dataset), through the one training loop.

Each step draws ``batch`` frames and ``points`` of each frame's labelled query points. Loss
(the paper's terms; weights for losses averaged over points, where the authors summed):
  w_udf · (|f_h − min(d_h, 0.1)| + |f_o − min(d_o, 0.1)|)        distances clamped at 0.1 m
  + w_parts · CE(parts)
  + w_rot · min_g ‖(R − R_gt·g)·M‖², w_centre · |c − c_gt|₁, w_vis · (v − v_gt)²  on points
    within 5 cm of the object (g, M: the template's symmetries, Symmetry.equivalents).

With ``floor`` (sifnet/floor.py) each training frame's floor is jittered as a fitted one is
(its height by ``floor_noise`` m, its normal by ``floor_tilt`` degrees) and withheld from
``floor_dropout`` of the frames, so the network also answers where no floor is found.

Under ``torchrun`` (WORLD_SIZE > 1) each process draws its own batches (seed + rank),
DistributedDataParallel averages the gradients (gloo on CPU, NCCL on GPUs), and rank 0
validates and writes the weights; every rank keeps its own checkpoint.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vistracker_ros.sifnet.model import SIFNet
from vistracker_ros.training import TrainState, data_fingerprint, train_network

__all__ = ["SifNetTrainConfig", "sifnet_loss", "train_sifnet"]

CLAMP = 0.1          # metres: distances are learned up to this
NEAR_OBJECT = 0.05   # metres: rotation, centre and visibility are learned this close to the object


@dataclass
class SifNetTrainConfig:
    iterations: int = 8000
    batch: int = 16
    points: int = 512
    lr: float = 1e-3
    encoder: str = "lite0"
    conditioning: bool = True
    context: bool = True
    floor: bool = False            # the floor's height as a point feature (with conditioning only: it comes from SMPL-T)
    floor_dropout: float = 0.15
    floor_noise: float = 0.02
    floor_tilt: float = 1.0
    width: int = 128
    w_udf: float = 10.0
    w_parts: float = 0.1
    w_rot: float = 1.0
    w_centre: float = 5.0
    w_vis: float = 1.0
    validate_every: int = 500
    seed: int = 0


class _Batches:
    """Tensors of a batch of frames from the arrays of ``dataset.load_cache``."""

    def __init__(self, data: dict[str, np.ndarray]) -> None:
        self.data = data
        self.n = len(data["points"])

    def take(self, frames: np.ndarray, point_idx: np.ndarray, device="cpu") -> dict[str, torch.Tensor]:
        d = self.data
        rows = frames[:, None]
        t = lambda a, dtype=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=device)  # noqa: E731
        out = {
            "masks": t(d["masks"][frames]) / 255, "triplane": t(d["triplane"][frames]), "k": t(d["k"][frames]),
            "box": t(d["box"][frames]), "centre": t(d["centre"][frames]), "points": t(d["points"][rows, point_idx]),
            "udf_h": t(d["udf_h"][rows, point_idx]), "udf_o": t(d["udf_o"][rows, point_idx]),
            "parts": t(d["parts"][rows, point_idx], torch.int64), "rotation": t(d["rotation"][frames]),
            "offset": t(d["offset"][frames]), "visibility": t(d["visibility"][frames]),
            "sym_g": t(d["sym_g"][frames]), "sym_m": t(d["sym_m"][frames]),
            "floor": t(d["floor"][frames]) if "floor" in d else torch.zeros(len(frames), 5, device=device),
        }
        if "maps0" in d:
            out["maps"] = [t(d["maps0"][frames]), t(d["maps1"][frames])]
        else:
            out["crop"] = t(d["crop"][frames]) / 255
        return out

    def sample(self, rng: np.random.Generator, batch: int, points: int, device="cpu",
               cfg: "SifNetTrainConfig | None" = None) -> dict[str, torch.Tensor]:
        frames = rng.integers(self.n, size=batch)
        idx = np.stack([rng.choice(self.data["points"].shape[1], points, replace=False) for _ in frames])
        b = self.take(frames, idx, device)
        if cfg is not None and cfg.floor:
            b["floor"] = _jitter_floor(b["floor"], rng, cfg)
        return b


def _jitter_floor(floor: torch.Tensor, rng: np.random.Generator, cfg: "SifNetTrainConfig") -> torch.Tensor:
    """(B, 5) floors (normal, offset, known) → as fitted ones might be: tilted, shifted, some withheld."""
    from scipy.spatial.transform import Rotation

    out = floor.clone()
    tilt = Rotation.from_rotvec(rng.normal(0, np.radians(cfg.floor_tilt), (len(floor), 3)))
    out[:, :3] = torch.as_tensor(tilt.apply(floor[:, :3].cpu().numpy()), dtype=floor.dtype, device=floor.device)
    out[:, 3] += torch.as_tensor(rng.normal(0, cfg.floor_noise, len(floor)), dtype=floor.dtype, device=floor.device)
    keep = torch.as_tensor(rng.random(len(floor)) >= cfg.floor_dropout, dtype=floor.dtype, device=floor.device)
    out[:, 4] *= keep
    out[out[:, 4] == 0] = 0.0
    return out


def sifnet_loss(pred: dict[str, torch.Tensor], b: dict[str, torch.Tensor], cfg: SifNetTrainConfig
                ) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted loss of a batch's predictions (``SIFNet.query``) and its terms (unweighted;
    udf and centre in metres, rotation squared)."""
    udf = (pred["udf_h"] - b["udf_h"].clamp(max=CLAMP)).abs().mean() + (pred["udf_o"] - b["udf_o"].clamp(max=CLAMP)).abs().mean()
    parts = F.cross_entropy(pred["parts"].reshape(-1, pred["parts"].shape[-1]), b["parts"].reshape(-1))
    near = (b["udf_o"] < NEAR_OBJECT).float()
    count = near.sum().clamp(min=1.0)
    target = b["rotation"][:, None] @ b["sym_g"]                                        # (B, G, 3, 3)
    diff = (pred["rotation"][:, :, None] - target[:, None]) @ b["sym_m"][:, None, None]  # (B, N, G, 3, 3)
    rot = ((diff ** 2).sum((-1, -2)).min(-1).values * near).sum() / count
    centre = ((pred["centre"] - b["offset"][:, None]).abs().sum(-1) * near).sum() / count
    vis = (((pred["visibility"] - b["visibility"][:, None]) ** 2) * near).sum() / count
    loss = cfg.w_udf * udf + cfg.w_parts * parts + cfg.w_rot * rot + cfg.w_centre * centre + cfg.w_vis * vis
    return loss, {"udf": udf.item(), "parts": parts.item(), "rot": rot.item(), "centre": centre.item(), "vis": vis.item()}


class _Query(torch.nn.Module):
    """A batch's predictions as one forward (what DistributedDataParallel wraps)."""

    def __init__(self, net: SIFNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        maps = b["maps"] if "maps" in b else self.net.encode_image(b["crop"])
        feats = self.net.frame_features(maps, b["masks"], b["triplane"], b["k"], b["box"], b["centre"], b.get("floor"))
        return self.net.query(feats, b["points"])


def train_sifnet(train: dict[str, np.ndarray], val: dict[str, np.ndarray] | None, out: Path, cfg: SifNetTrainConfig,
                 checkpoint: Path | None = None) -> SIFNet:
    """Train (resumably through ``checkpoint``); the weights with the lowest validation loss go to ``out``
    (the last ones without ``val``)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = "cpu"
    if world > 1:
        import torch.distributed as dist

        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
        if torch.cuda.is_available():
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
            torch.cuda.set_device(device)
    state = TrainState(cfg.seed + 1000 * rank)
    net = SIFNet(cfg.encoder, cfg.conditioning, cfg.width, context=cfg.context,
                 floor=cfg.floor and cfg.conditioning).to(device)
    query = _Query(net)
    model: torch.nn.Module = query
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(query)
        if checkpoint is not None:
            checkpoint = checkpoint.with_name(f"{checkpoint.name}.rank{rank}")
    trained = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(trained, lr=cfg.lr)
    batches = _Batches(train)
    run = dict(asdict(cfg), world=world, data=data_fingerprint(
        train[k][::7] for k in ("points", "udf_o", "rotation", "centre")))

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        b = batches.sample(rng, cfg.batch, cfg.points, device, cfg)
        return sifnet_loss(model(b), b, cfg)[0]

    validate = None
    if val is not None and rank == 0:
        vb = _Batches(val)
        vrng = np.random.default_rng(12345)
        frames = vrng.choice(vb.n, min(vb.n, 256), replace=False)
        fixed = [(frames[i:i + 32], np.stack([vrng.choice(val["points"].shape[1], cfg.points, replace=False)
                                              for _ in frames[i:i + 32]])) for i in range(0, len(frames), 32)]

        def validate() -> dict[str, float]:
            terms: dict[str, list] = {}
            with torch.no_grad():
                for f, idx in fixed:
                    b = vb.take(f, idx, device)
                    loss, parts = sifnet_loss(query(b), b, cfg)
                    for k, v in dict(parts, val=loss.item()).items():
                        terms.setdefault(k, []).append(v)
            m = {k: float(np.mean(v)) for k, v in terms.items()}
            return {"val": m.pop("val"), **{f"val_{k}": v for k, v in m.items()}}

    def on_best(step: int, err: float) -> None:
        net.save(out, step=step, val=err, trained_on=batches.n, **asdict(cfg))

    train_network(model, opt, state, loss_fn, what="sifnet" + ("" if world == 1 else f" rank {rank}"),
                  iterations=cfg.iterations, lr=cfg.lr, report_every=cfg.validate_every, run_config=run,
                  checkpoint=checkpoint, warmup=200, clip_grad=1.0, validate=validate,
                  on_best=on_best if rank == 0 else None)
    if rank == 0 and validate is None:
        net.save(out, step=state.step, trained_on=batches.n, **asdict(cfg))
    if world > 1:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()
    from vistracker_ros.sifnet.model import load_sifnet
    return load_sifnet(out)
