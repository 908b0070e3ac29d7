"""A learned object mask: the object's visible mask in a frame, from the image, where the object
is expected (the previous mask moved by the flow, or a box) and the person's mask.

GrabCut, the mask tracker's refinement without it, models colours alone: between a table's
legs it takes the floor tiles, and a thin object split by the person loses its ends (the
failures in docs/detection.md). This network sees the crop around the expected mask through
the frozen ImageNet EfficientNet-Lite0 of SIF-Net's wheel (its stride-8 and stride-16 maps),
and a small trained decoder fuses them with the expected mask and the person's mask into
the object's probability per pixel, at a quarter of the crop's resolution and refined at
half of it on the crop's colours.

Trained by ``vistracker train segmenter`` on the data engine's renders, with the expected
mask made from the true mask of an earlier frame, perturbed as a tracker's would be; the
trained part ships in ``detection/data/segmenter_lite0.pt`` (the encoder is the wheel's).
"""
from __future__ import annotations

import zlib
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from vistracker_ros.detection.crops import lite_features, square_crop, square_warp

__all__ = ["CROP", "SEGMENTER_PATH", "MaskSegmenter", "crop_box", "load_segmenter", "train_segmenter"]

SEGMENTER_PATH = Path(__file__).parent / "data" / "segmenter_lite0.pt"
CROP = 128          # the encoder's input, px
OUT = CROP // 2     # the decoder's output and the refinement's input, px
# The crop: the expected mask's box, its larger side times this plus a margin: the object may
# have moved or turned that far since the mask it comes from.
CONTEXT, MARGIN = 1.6, 16


def crop_box(prior: np.ndarray) -> tuple[float, float, float] | None:
    """(H, W) bool expected mask → the crop's centre x, y and side, px; None if it is empty."""
    from vistracker_ros.detection.object_mask import mask_box

    box = mask_box(prior)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    return (x0 + x1) / 2, (y0 + y1) / 2, CONTEXT * max(x1 - x0, y1 - y0) + MARGIN


def _conv(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class MaskSegmenter(nn.Module):
    """The frozen Lite0 and the trained decoder.

    ``decode(s8, s16, rgb, masks)``: the encoder's (B, 40, 16, 16) and (B, 112, 8, 8) maps of
    a CROP² crop, the crop's colours (B, 3, OUT, OUT) in [0, 1] and the expected and person
    masks (B, 2, OUT, OUT) in {0, 1} → logits (B, 1, OUT, OUT) of the object's visible mask.
    """

    def __init__(self) -> None:
        super().__init__()
        from vistracker_ros.sifnet.encoder import LiteEncoder

        self.config: dict = {}   # no constructor arguments (training.save_network keeps them)
        self.encoder = LiteEncoder(CROP)
        self.reduce8, self.reduce16 = nn.Conv2d(40, 32, 1), nn.Conv2d(112, 32, 1)
        # Narrow at the larger sizes: a training step costs the decoder alone, on this CPU.
        self.at16 = nn.Sequential(_conv(64 + 2, 48), _conv(48, 48))            # 16² (stride 8)
        self.at32 = _conv(48 + 2, 24)                                          # 32²
        self.at64 = nn.Sequential(_conv(24 + 5, 8), nn.Conv2d(8, 1, 1))        # 64², with the colours

    def decode(self, s8: torch.Tensor, s16: torch.Tensor, rgb: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        up = lambda x, n: nn.functional.interpolate(x, size=(n, n), mode="bilinear", align_corners=False)  # noqa: E731
        down = lambda x, n: nn.functional.adaptive_avg_pool2d(x, n)  # noqa: E731
        x = torch.cat([self.reduce8(s8.float()), up(self.reduce16(s16.float()), 16), down(masks, 16)], 1)
        x = torch.cat([up(self.at16(x), 32), down(masks, 32)], 1)
        return self.at64(torch.cat([up(self.at32(x), OUT), rgb, masks], 1))

    def features(self, crops: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, CROP, CROP, 3) uint8 → the encoder's two maps (no gradient)."""
        s8, s16 = lite_features(self.encoder, crops)
        return s8, s16

    def segment(self, rgb: np.ndarray, prior: np.ndarray, person: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB, the expected (H, W) bool mask, the person's (H, W) bool mask →
        the object's (H, W) bool mask (empty where ``prior`` is)."""
        h, w = prior.shape
        box = crop_box(prior)
        if box is None:
            return np.zeros((h, w), bool)
        inputs = _inputs(rgb, prior, person, box)
        s8, s16 = self.features(inputs["crop"][None])
        with torch.no_grad():
            logits = self.decode(s8, s16, _colours(inputs["rgb"][None]),
                                 torch.from_numpy(inputs["masks"][None]).float())[0, 0].numpy()
        # Back onto the image: the crop's probabilities warped into the frame.
        full = cv2.warpAffine(logits, square_warp(box, OUT), (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=-10.0)
        return full > 0


def _inputs(rgb: np.ndarray, prior: np.ndarray, person: np.ndarray, box) -> dict[str, np.ndarray]:
    """One sample's crops: the encoder's (CROP, CROP, 3) uint8 and the decoder's (OUT, OUT, 3)
    colours and (2, OUT, OUT) uint8 masks."""
    masks = np.stack([square_crop(m.astype(np.uint8), box, OUT, nearest=True) for m in (prior, person)])
    return {"crop": square_crop(rgb, box, CROP), "rgb": square_crop(rgb, box, OUT), "masks": masks}


def _colours(rgb: np.ndarray) -> torch.Tensor:
    """(B, OUT, OUT, 3) uint8 → the decoder's (B, 3, OUT, OUT) colours in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float() / 255


def load_segmenter(path: str | Path = SEGMENTER_PATH) -> MaskSegmenter:
    """The decoder from ``path``; the encoder's weights come from its wheel."""
    from vistracker_ros.training import load_network

    return load_network(MaskSegmenter, path, "vistracker train segmenter", frozen="encoder.")


def perturbed_prior(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A (H, W) bool true mask of an earlier frame → an expected mask as the tracker's would be:
    shifted and scaled by up to 10 % of its size, eroded or dilated, with a part cut away now
    and then, or only its box (a start from a box)."""
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    size = max(np.ptp(xs), np.ptp(ys)) + 1
    if rng.random() < 0.15:
        out = np.zeros_like(mask)
        out[ys.min():ys.max() + 1, xs.min():xs.max() + 1] = True
        return out
    cx, cy = xs.mean(), ys.mean()
    s = rng.uniform(0.9, 1.1)
    dx, dy = rng.uniform(-0.1, 0.1, 2) * size
    warp = np.array([[s, 0, (1 - s) * cx + dx], [0, s, (1 - s) * cy + dy]])
    out = cv2.warpAffine(mask.astype(np.uint8), warp, (w, h), flags=cv2.INTER_NEAREST)
    r = int(rng.integers(0, max(2, int(0.06 * size))))
    if r:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        out = cv2.dilate(out, k) if rng.random() < 0.5 else cv2.erode(out, k)
    if rng.random() < 0.25 and out.any():
        # A part missing, as behind the person for a moment.
        ys2, xs2 = np.nonzero(out)
        px, py = rng.choice(xs2), rng.choice(ys2)
        half = int(rng.uniform(0.15, 0.4) * size)
        out[max(py - half, 0):py + half, max(px - half, 0):px + half] = 0
    return out.astype(bool) if out.sum() >= 20 else mask.copy()


def _prepare_sequence(net: MaskSegmenter, seq_dir: Path, every: int, seed: int) -> dict[str, np.ndarray]:
    """Samples of every ``every``-th frame of one sequence whose object shows (at least 40
    pixels): the expected mask from the true mask 1–6 frames before, perturbed; the encoder's
    maps, the decoder's inputs and the target at OUT²."""
    from vistracker_ros.data.behave import BehaveSequence

    seq = BehaveSequence(seq_dir)
    rng = np.random.default_rng([seed, zlib.crc32(seq_dir.name.encode())])
    out: dict[str, list] = {k: [] for k in ("s8", "s16", "rgb", "masks", "target")}
    for t in range(6, len(seq), every):
        f = seq.frame(t)
        if f.object_mask.sum() < 40:
            continue
        before = seq.frame(t - int(rng.choice([1, 1, 1, 2, 3, 6]))).object_mask
        prior = perturbed_prior(before if before.sum() >= 40 else f.object_mask, rng)
        box = crop_box(prior)
        inputs = _inputs(f.image, prior, f.person_mask, box)
        s8, s16 = net.features(inputs["crop"][None])
        out["s8"].append(s8[0].half().numpy())
        out["s16"].append(s16[0].half().numpy())
        out["rgb"].append(inputs["rgb"])
        out["masks"].append(inputs["masks"])
        out["target"].append(square_crop(f.object_mask.astype(np.uint8), box, OUT, nearest=True))
    shapes = {"s8": (40, CROP // 8, CROP // 8), "s16": (112, CROP // 16, CROP // 16), "rgb": (OUT, OUT, 3),
              "masks": (2, OUT, OUT), "target": (OUT, OUT)}
    return {k: np.stack(v) if v else np.zeros((0, *shapes[k]), np.float16 if k[0] == "s" else np.uint8)
            for k, v in out.items()}


def _prepare(net: MaskSegmenter, folder: Path, every: int, seed: int, progress=print) -> dict[str, np.ndarray]:
    """``_prepare_sequence`` over a split folder, each sequence's samples cached once in
    ``FOLDER_segmenter_lite0/`` beside it (a re-run, or a second split, reuses them)."""
    seqs = sorted(p.parent for p in Path(folder).glob("*/gt.json"))
    if not seqs:
        raise FileNotFoundError(f"{folder}: no sequence folders with gt.json")
    cache = Path(folder).parent / f"{Path(folder).name}_segmenter_lite0"
    cache.mkdir(parents=True, exist_ok=True)
    parts = []
    for n, seq_dir in enumerate(seqs, 1):
        path = cache / f"{seq_dir.name}_every{every}_seed{seed}.npz"
        if not path.is_file():
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, **_prepare_sequence(net, seq_dir, every, seed))
            tmp.replace(path)
        parts.append(dict(np.load(path)))
        progress(f"\r[{n}/{len(seqs)}] {seq_dir.name}: {sum(len(q['target']) for q in parts)} samples", end="")
    progress("")
    return {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}


def _batch(data: dict, idx: np.ndarray) -> tuple[torch.Tensor, ...]:
    return (torch.from_numpy(data["s8"][idx]), torch.from_numpy(data["s16"][idx]),
            _colours(data["rgb"][idx]),
            torch.from_numpy(data["masks"][idx]).float(), torch.from_numpy(data["target"][idx]).float()[:, None])


def _loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy plus the soft IoU's complement (thin and small objects count as much as large ones)."""
    p = torch.sigmoid(logits)
    inter = (p * target).sum((1, 2, 3))
    union = (p + target - p * target).sum((1, 2, 3)).clamp_min(1.0)
    return nn.functional.binary_cross_entropy_with_logits(logits, target) + (1 - inter / union).mean()


def train_segmenter(data: Path, val: Path | None, out: Path, every: int = 2, iterations: int = 4000,
                    lr: float = 3e-3, batch: int = 32, seed: int = 0, checkpoint: Path | None = None) -> dict:
    """The decoder on the sequences of ``data`` (a split folder), picked on ``val``'s by its
    mean IoU; samples prepared once (see ``_prepare``) in ``DATA_segmenter_lite0/`` beside
    the folder. Returns the final training loss and the best validation IoU."""
    from vistracker_ros.training import TrainState, data_fingerprint, save_network, train_network

    net = MaskSegmenter()
    data, val = Path(data), None if val is None else Path(val)
    train = _prepare(net, data, every, seed)
    held = None if val is None else _prepare(net, val, 5, seed + 1)
    state = TrainState(seed)
    params = [p for n, p in net.named_parameters() if not n.startswith("encoder.")]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)

    def loss_fn(rng):
        idx = rng.integers(len(train["target"]), size=batch)
        *inputs, target = _batch(train, idx)
        return _loss(net.decode(*inputs), target)

    def val_iou() -> float:
        ious = []
        with torch.no_grad():
            for j in range(0, len(held["target"]), 128):
                *inputs, target = _batch(held, np.arange(j, min(j + 128, len(held["target"]))))
                m = net.decode(*inputs) > 0
                t = target > 0.5
                ious.append(((m & t).sum((1, 2, 3)) / (m | t).sum((1, 2, 3)).clamp_min(1)).numpy())
        return float(np.concatenate(ious).mean())

    def save(*_):
        save_network(net, out, frozen="encoder.", every=every, seed=seed)

    config = {"what": "segmenter", "every": every, "iterations": iterations, "lr": lr, "batch": batch, "seed": seed,
              "data": data_fingerprint([train["target"][::50], train["masks"][::50]])}
    train_network(net, opt, state, loss_fn, what="segmenter", iterations=iterations, lr=lr, report_every=250,
                  run_config=config, checkpoint=checkpoint,
                  validate=None if held is None else (lambda: {"val": 1 - val_iou()}), on_best=save)
    if held is None:
        save()
    return {"samples": len(train["target"]), "val_iou": None if held is None else 1 - state.best}
