"""Whether the person turns their back to the camera, from the image: MediaPipe's mirrored back views.

MediaPipe's landmarks assume a person who faces the camera. Seen from behind, it often names
the left side right and the right side left (500 of the test split's 5 825 frames with a
person: test019 and test003 most, docs/detection.md). The 2D keypoints cannot tell the two
apart, since a back view and the mirrored front view project alike; the image can. A
logistic regression on frozen ImageNet EfficientNet-Lite0 features (the wheel SIF-Net's
encoder comes from) of the head-and-torso crop, RGB × person mask, says whether the person
faces away; where it says so and MediaPipe's labels put the left shoulder on the image's
right (a person facing the camera), the stream swaps the landmarks' sides.

Trained on the data engine's renders by ``vistracker train facing``; its weights (a few
kilobytes: the encoder is the wheel's) ship in ``detection/data/facing_lite0.pt``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from vistracker_ros.body.layouts import layout_names, side_swap
from vistracker_ros.detection.crops import lite_features, square_crop

__all__ = ["AWAY_ABOVE", "FACING_EVERY", "FACING_PATH", "FacingCheck", "FacingClassifier", "facing_crop", "facing_labels", "labels_face_camera",
           "load_facing", "train_facing", "unmirror"]

FACING_PATH = Path(__file__).parent / "data" / "facing_lite0.pt"
CROP = 96
# BODY_25 nose, neck, shoulders, mid-hip, hips, eyes, ears: the crop's box.
HEAD_TORSO = (0, 1, 2, 5, 8, 9, 12, 15, 16, 17, 18)
MIN_CONFIDENCE = 0.3
_R_SHOULDER, _L_SHOULDER = 2, 5
_SWAP33 = side_swap(layout_names("mediapipe33"))
# The probability of turned away above which MediaPipe's sides are swapped.
AWAY_ABOVE = 0.8
FACING_EVERY = 4   # frames per run of the classifier in a stream (FacingCheck)


def facing_crop(rgb: np.ndarray, person_mask: np.ndarray, keypoints: np.ndarray) -> np.ndarray | None:
    """(H, W, 3) uint8 RGB, (H, W) bool mask, (25, 3) BODY_25 keypoints (px, confidence) →
    (CROP, CROP, 3) uint8: the square 1.3 times the box of the head and torso keypoints, the
    pixels outside the person black. None with fewer than 4 of those keypoints."""
    p = np.asarray(keypoints)[list(HEAD_TORSO)]
    p = p[p[:, 2] > MIN_CONFIDENCE, :2]
    if len(p) < 4:
        return None
    (x0, y0), (x1, y1) = p.min(0), p.max(0)
    box = ((x0 + x1) / 2, (y0 + y1) / 2, 1.3 * max(x1 - x0, y1 - y0, 16.0))
    return square_crop(rgb * np.asarray(person_mask, bool)[..., None].astype(np.uint8), box, CROP)


def labels_face_camera(keypoints: np.ndarray, margin: float = 0.1) -> bool:
    """Whether BODY_25 keypoints (25, 3) name a person facing the camera: the left shoulder
    lies to the image's right of the right shoulder by ``margin`` of the keypoints' height."""
    k = np.asarray(keypoints)
    if k[_L_SHOULDER, 2] <= MIN_CONFIDENCE or k[_R_SHOULDER, 2] <= MIN_CONFIDENCE:
        return False
    seen = k[k[:, 2] > MIN_CONFIDENCE, 1]
    return bool(k[_L_SHOULDER, 0] - k[_R_SHOULDER, 0] > margin * max(np.ptp(seen), 1.0))


def unmirror(landmarks: np.ndarray) -> np.ndarray:
    """(33, 3) MediaPipe landmarks with their left and right sides swapped."""
    return np.asarray(landmarks)[_SWAP33]


class FacingCheck:
    """One stream's check: ``__call__(rgb, person)`` gives a ``PersonDetection`` with its sides
    swapped where MediaPipe's labels face the camera and the classifier sees the person turned
    away (probability above ``away_above``), None otherwise.

    The classifier runs on one frame in ``every`` whose labels face the camera and its
    probability stands for the frames between: a person turns around over seconds, and a run
    costs 5–10 ms on this CPU beside MediaPipe (the stream's budget is 40 ms a frame)."""

    def __init__(self, classifier: "FacingClassifier", away_above: float = AWAY_ABOVE, every: int = FACING_EVERY):
        self.classifier, self.away_above, self.every = classifier, away_above, max(1, int(every))
        self._frame = 0
        self._last: tuple[int, float | None] | None = None   # (frame, probability) of the latest run

    def __call__(self, rgb: np.ndarray, person):
        from vistracker_ros.detection.person import PersonDetection, body25_from_mediapipe

        self._frame += 1
        if not labels_face_camera(person.keypoints):
            return None
        if self._last is None or self._frame - self._last[0] >= self.every:
            self._last = (self._frame, self.classifier.p_away(rgb, person.mask, person.keypoints))
        away = self._last[1]
        if away is None or away <= self.away_above:
            return None
        landmarks = unmirror(person.landmarks)
        return PersonDetection(landmarks, body25_from_mediapipe(landmarks, (rgb.shape[1], rgb.shape[0])), person.mask)


class FacingClassifier(nn.Module):
    """The frozen Lite0 encoder and a linear head: crops (B, CROP, CROP, 3) uint8 → the
    probability (B,) that the person faces away from the camera.

    Features (B, 488): the stride-8 map (40 channels) averaged over the crop and the stride-16
    map (112) averaged over each quarter (where the face is counts), standardised by the
    training set's mean and deviation (buffers kept with the head)."""

    features_dim = 40 + 4 * 112

    def __init__(self) -> None:
        super().__init__()
        from vistracker_ros.sifnet.encoder import LiteEncoder

        self.config: dict = {}   # no constructor arguments (training.save_network keeps them)
        self.encoder = LiteEncoder(CROP)
        self.head = nn.Linear(self.features_dim, 1)
        self.register_buffer("mean", torch.zeros(self.features_dim))
        self.register_buffer("scale", torch.ones(self.features_dim))

    def features(self, crops: np.ndarray) -> torch.Tensor:
        s8, s16 = lite_features(self.encoder, crops)
        return torch.cat([s8.mean((2, 3)), nn.functional.adaptive_avg_pool2d(s16, 2).flatten(1)], 1)

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        """(B, 488) raw features → (B,) logits of facing away."""
        return self.head((features - self.mean) / self.scale)[:, 0]

    def p_away(self, rgb: np.ndarray, person_mask: np.ndarray, keypoints: np.ndarray) -> float | None:
        """One frame's probability that its person faces away; None without a crop."""
        crop = facing_crop(rgb, person_mask, keypoints)
        if crop is None:
            return None
        with torch.no_grad():
            return float(torch.sigmoid(self.logits(self.features(crop[None])))[0])


def load_facing(path: str | Path = FACING_PATH) -> FacingClassifier:
    """The head and standardisation from ``path``; the encoder's weights come from its wheel."""
    from vistracker_ros.training import load_network

    return load_network(FacingClassifier, path, "vistracker train facing", frozen="encoder.")


# Frames whose body turns less than this from side-on (|cos| of the angle between its forward
# direction and the direction to the camera) are left out of training and validation: from
# the side, facing and turned away are not distinct.
SIDE_ON = 0.3


def facing_labels(global_orient: np.ndarray, transl: np.ndarray) -> np.ndarray:
    """(T, 3) axis-angle roots and (T, 3) root positions (camera frame) → (T,) the cosine
    between the body's forward direction (+z of the canonical body) and the direction from
    the body to the camera: > 0 facing the camera, < 0 turned away."""
    from scipy.spatial.transform import Rotation

    forward = Rotation.from_rotvec(np.asarray(global_orient, np.float64)).apply([0.0, 0.0, 1.0])
    to_camera = -np.asarray(transl, np.float64)
    return np.einsum("ij,ij->i", forward, to_camera / np.linalg.norm(to_camera, axis=1, keepdims=True))


def _facing_data(net: FacingClassifier, folder: Path, every: int, progress=print) -> tuple[torch.Tensor, np.ndarray]:
    """Every ``every``-th frame of each sequence of a `bench detector` copy (the detector's
    keypoints and person masks, the ground truth's bodies) → features (N, 488) and the
    cosines (N,) of ``facing_labels``, side-on frames left out."""
    from vistracker_ros.data.behave import BehaveSequence

    seqs = sorted(p.parent for p in Path(folder).glob("*/gt.json"))
    if not seqs:
        raise FileNotFoundError(f"{folder}: no sequence folders with gt.json")
    feats, cosines = [], []
    for n, seq_dir in enumerate(seqs, 1):
        seq = BehaveSequence(seq_dir)
        gt = {f.name: f for f in seq.ground_truth().frames}
        crops, roots = [], []
        for i in range(0, len(seq), every):
            f = seq.frame(i)
            g = gt.get(f.name)
            if g is None or g.body is None:
                continue
            crop = facing_crop(f.image, f.person_mask, f.keypoints)
            if crop is not None:
                crops.append(crop)
                roots.append((g.body["global_orient"], g.body["transl"]))
        if crops:
            cos = facing_labels(np.array([r[0] for r in roots]), np.array([r[1] for r in roots]))
            keep = np.abs(cos) >= SIDE_ON
            if keep.any():
                feats.append(torch.cat([net.features(np.stack(crops)[keep][j:j + 64])
                                        for j in range(0, int(keep.sum()), 64)]))
                cosines.append(cos[keep])
        progress(f"\r[{n}/{len(seqs)}] {seq_dir.name}: {sum(len(c) for c in cosines)} frames", end="")
    progress("")
    if not feats:
        raise FileNotFoundError(f"{folder}: no frame with a person facing or turned from the camera")
    return torch.cat(feats), np.concatenate(cosines)


def train_facing(data: Path, val: Path | None, out: Path, every: int = 10, iterations: int = 2000, lr: float = 1e-2,
                 seed: int = 0, checkpoint: Path | None = None, l2: float = 1e-2) -> dict:
    """The head on `bench detector` copies of the training (``data``) and validation splits:
    logistic regression (binary cross-entropy and ``l2`` times the squared weights), batches of 256, through the
    project's training loop; the weights with the lowest validation error are written to
    ``out`` (the last ones without ``val``). Returns the final training and validation errors."""
    from vistracker_ros.training import TrainState, save_network, train_network

    net = FacingClassifier()
    x, cos = _facing_data(net, data, every)
    y = torch.from_numpy(cos < 0).float()
    net.mean.copy_(x.mean(0))
    net.scale.copy_(x.std(0) + 1e-6)
    xv, yv = None, None
    if val is not None:
        xv, cv = _facing_data(net, val, every)
        yv = torch.from_numpy(cv < 0)
    state = TrainState(seed)
    opt = torch.optim.Adam(net.head.parameters(), lr=lr)

    def loss_fn(rng):
        # The penalty matters: with weight decay alone (AdamW, 0.01) the head learnt the
        # training renders by heart (training error 0) and erred on 7.8 % of the validation frames.
        idx = torch.from_numpy(rng.integers(len(x), size=256))
        return (nn.functional.binary_cross_entropy_with_logits(net.logits(x[idx]), y[idx])
                + l2 * (net.head.weight ** 2).sum())

    def error(features, labels) -> float:
        with torch.no_grad():
            return float(((net.logits(features) > 0) != labels.bool()).float().mean())

    def save(*_):
        save_network(net, out, frozen="encoder.", every=every, seed=seed)

    config = {"what": "facing", "every": every, "iterations": iterations, "lr": lr, "l2": l2, "seed": seed,
              "frames": len(x), "positives": int(y.sum())}
    train_network(net, opt, state, loss_fn, what="facing", iterations=iterations, lr=lr, report_every=200,
                  run_config=config, checkpoint=checkpoint,
                  validate=None if xv is None else (lambda: {"val": error(xv, yv)}),
                  on_best=save)
    if xv is None:
        save()
    return {"train_error": error(x, y), "val_error": None if xv is None else error(xv, yv), "frames": len(x)}
