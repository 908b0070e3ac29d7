"""A learned per-frame initialiser for the prefit, standing in for FrankMocap: 2D keypoints → body.

An MLP reads one frame's detected keypoints, normalised for where the person stands in
the image and how large they appear, and predicts the camera-frame global orientation
and joint rotations (6D) and the shape. It is trained on the data engine's training split
(the noisy detections against the ground-truth bodies) by `vistracker train lifter`; the
prefit's optimisation then places the body in depth and refines it against the keypoints.

The split's bodies are few and their views correlated (a few hundred frames of one
person from one camera per sequence), so on them alone the lifter overfits within a third
of its schedule. Part of every batch is therefore drawn as new views of the same bodies
(``TurnedViews``): turned about the vertical, moved in view, and detected
through the data engine's noise model.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import roma
import torch
from torch import nn

from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.training import TrainState, data_fingerprint, load_network, save_network, train_network

__all__ = ["LIFTER_MEDIAPIPE_PATH", "LIFTER_PATH", "KeypointLifter", "LifterData", "LifterTrainConfig", "TurnedViews", "keypoint_features",
           "load_lifter", "load_lifter_data", "train_lifter"]

LIFTER_PATH = Path(__file__).with_name("data") / "lifter_anny_body25.pt"
# The same network trained on the built-in detector's (MediaPipe's) keypoints of the training
# split, mapped to BODY_25: what video: and camera: sources start their fit from.
LIFTER_MEDIAPIPE_PATH = LIFTER_PATH.with_name("lifter_anny_body25_mediapipe.pt")
MIN_CONFIDENCE = 0.2


def keypoint_features(keypoints: np.ndarray, k: CameraIntrinsics | np.ndarray) -> np.ndarray:
    """(T, K, 3) pixel keypoints with confidence → (T, 3K + 3) lifter input.

    ``k``: the camera, or (T, 4) fx, fy, cx, cy per frame. Keypoints below MIN_CONFIDENCE
    count as missing (zero). The rest are centred on their mean and divided by their RMS
    spread; appended are the centre's viewing ray (x, y over focal length), which sets how
    the camera sees the body's orientation, and the log of the spread over the focal
    length, a cue for size and distance.
    """
    if isinstance(k, CameraIntrinsics):
        k = np.array([[k.fx, k.fy, k.cx, k.cy]])
    fx, fy, cx, cy = np.asarray(k, np.float64).T
    kp = np.asarray(keypoints, np.float64)
    conf = np.where(kp[..., 2] >= MIN_CONFIDENCE, kp[..., 2], 0.0)
    w = conf > 0
    n = np.maximum(w.sum(1, keepdims=True), 1)
    centre = (kp[..., :2] * w[..., None]).sum(1) / n
    spread = np.sqrt((((kp[..., :2] - centre[:, None]) ** 2).sum(-1) * w).sum(1, keepdims=True) / n)
    spread = np.maximum(spread, 1.0)
    xy = (kp[..., :2] - centre[:, None]) / spread[..., None] * w[..., None]
    ray = np.stack([(centre[:, 0] - cx) / fx, (centre[:, 1] - cy) / fy], 1)
    size = np.log(spread / fy[:, None])
    return np.concatenate([xy.reshape(len(kp), -1), conf, ray, size], 1).astype(np.float32)


class KeypointLifter(nn.Module):
    """(B, 3K + 3) features → global orientation (B, 3, 3), joint rotations (B, J, 3, 3), shape (B, S)."""

    def __init__(self, in_dim: int, joints: int, shape_dim: int, hidden: int = 512, blocks: int = 2,
                 dropout: float = 0.1, layout: str = "body25") -> None:
        super().__init__()
        self.config = dict(in_dim=in_dim, joints=joints, shape_dim=shape_dim, hidden=hidden, blocks=blocks,
                           dropout=dropout, layout=layout)
        self.joints, self.shape_dim, self.layout = joints, shape_dim, layout  # layout: the keypoints it reads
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


def load_lifter(path: str | Path | None = None) -> KeypointLifter:
    """The trained keypoint lifter in eval mode (None: the packaged BODY_25 one)."""
    return load_network(KeypointLifter, LIFTER_PATH if path is None else path, "vistracker train lifter")


@dataclass
class LifterTrainConfig:
    iterations: int = 12000
    batch: int = 256
    lr: float = 1e-3
    w_shape: float = 1.0
    turned: float = 0.5           # share of each batch drawn as new views (TurnedViews); 0: the split's only
    layout: str = "body25"        # the keypoints it reads (BehaveSequence.keypoints)
    mirrored: float = 0.0         # share of those views mirrored left to right (0.5 tried: val CD w=10 worse)
    validate_every: int = 1000
    seed: int = 0


@dataclass
class LifterData:
    """A split's frames for the lifter: features (N, F) of the detections, the ground-truth
    body arrays of the N frames (global_orient, body_pose, transl, shape), and each frame's
    camera (N, 6): fx, fy, cx, cy, width, height."""

    features: np.ndarray
    bodies: dict[str, np.ndarray]
    cameras: np.ndarray


class TurnedViews:
    """New views of ground-truth bodies, as the detector would see them.

    A drawn body is mirrored left to right in a share ``mirrored`` of the views
    (``BodyModel.mirror``; off by default: at 0.5 the batch fit's CD w=10 on the validation
    split rose from 10.04 to 11.09 cm, every frame scored), turned about the camera's
    vertical axis through its root by a uniform angle (about its own up axis, a leaning
    body would lean the other way once turned round: a forward lean read backwards is the
    push poses' failure), moved to another distance (×0.8–1.5, 1.2–8 m) and place in view,
    and its BODY_25 keypoints are projected and passed through the data engine's detector
    noise (``DetectorNoise.detect``).
    What the renderer would hide is approximated: a keypoint is behind the body when one of
    the body's own vertices projects within 2.5 cm of it and lies more than the detector's
    margin in front; and in half the views an object-sized disc (10–35 cm) around a hand,
    elbow or knee hides what it covers.
    """

    OCCLUDER_NAMES = ("right_wrist", "left_wrist", "right_elbow", "left_elbow", "right_knee", "left_knee")

    def __init__(self, data: LifterData, model=None, mirrored: float = 0.0, layout: str = "body25") -> None:
        from vistracker_ros.body import create_body_model
        from vistracker_ros.body.layouts import layout_names
        from vistracker_ros.data.detector import DetectorNoise

        self.model = model if model is not None else create_body_model("anny", "fitting_body")
        self.bodies = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in data.bodies.items()}
        self.cameras = np.asarray(data.cameras, np.float64)
        self.mirrored, self.layout = mirrored, layout
        self.detector = DetectorNoise(layout=layout)
        names = layout_names(layout)
        self.occluder_joints = np.array([names.index(n) for n in self.OCCLUDER_NAMES])

    def sample(self, rng: np.random.Generator,
               idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        """New views of the frames ``idx`` (B,): detections (B, K, 3) of the layout (pixels, confidence),
        the body arrays seen, and the cameras (B, 4) fx, fy, cx, cy."""
        from vistracker_ros.body import BodyParams

        b = len(idx)
        cam = self.cameras[idx]
        fx, fy, cx, cy, w, h = (cam[:, i:i + 1] for i in range(6))
        names = ("global_orient", "body_pose", "transl", "shape")
        arrays = {n: self.bodies[n][idx].clone() for n in names}
        if self.mirrored > 0:  # no draw otherwise: the shipped lifter's views stay reproducible
            flip = np.flatnonzero(rng.random(b) < self.mirrored)
            with torch.no_grad():
                mirrored = self.model.mirror(BodyParams(*(arrays[n][flip] for n in names)))
            for n in names:
                arrays[n][flip] = getattr(mirrored, n)
        body = BodyParams(*(arrays[n] for n in names))
        turn = roma.rotvec_to_rotmat(torch.as_tensor(
            np.stack([np.zeros(b), rng.uniform(-np.pi, np.pi, b), np.zeros(b)], 1), dtype=torch.float32))
        orient = roma.rotmat_to_rotvec(turn @ roma.rotvec_to_rotmat(body.global_orient))
        transl = body.transl.numpy().astype(np.float64)
        depth = np.clip(transl[:, 2:] * np.exp(rng.uniform(np.log(0.8), np.log(1.5), (b, 1))), 1.2, 8.0)
        u = np.clip(fx * transl[:, :1] / transl[:, 2:] + cx + rng.normal(0, 0.05, (b, 1)) * w, 0.1 * w, 0.9 * w)
        v = np.clip(fy * transl[:, 1:2] / transl[:, 2:] + cy + rng.normal(0, 0.05, (b, 1)) * h, 0.1 * h, 0.9 * h)
        transl = np.concatenate([(u - cx) / fx * depth, (v - cy) / fy * depth, depth], 1)
        params = BodyParams(orient, body.body_pose, torch.as_tensor(transl, dtype=torch.float32), body.shape)
        with torch.no_grad():
            out = self.model(params)
            keypoints = self.model.keypoints(out, self.layout)
            points = torch.cat([keypoints, out.vertices], 1).numpy().astype(np.float64)
        # Each view has its own camera, so the projection is written out (geometry.project takes one).
        z = points[..., 2]
        uv = np.stack([fx * points[..., 0] / z + cx, fy * points[..., 1] / z + cy], -1)
        k = keypoints.shape[1]
        kp_uv, kp_z, vert_uv, vert_z = uv[:, :k], z[:, :k], uv[:, k:], z[:, k:]
        radius = torch.as_tensor(fy * 0.025 / kp_z)                               # (B, K) pixels
        near = torch.cdist(torch.as_tensor(kp_uv), torch.as_tensor(vert_uv)) < radius[..., None]
        in_front = torch.as_tensor(vert_z[:, None] < kp_z[..., None] - self.detector.self_margin_m)
        occ = np.where((near & in_front).any(-1).numpy(), 2, 0)
        disc = rng.random(b) < 0.5
        centre = kp_uv[np.arange(b), rng.choice(self.occluder_joints, b)]
        disc_px = fy[:, 0] * rng.uniform(0.10, 0.35, b) / kp_z.mean(1)
        covered = disc[:, None] & (np.linalg.norm(kp_uv - centre[:, None], axis=-1) < disc_px[:, None])
        occ = np.where(covered, 1, occ)
        outside = (kp_uv[..., 0] < 0) | (kp_uv[..., 0] >= w) | (kp_uv[..., 1] < 0) | (kp_uv[..., 1] >= h) | (kp_z <= 0)
        occ = np.where(outside, 3, occ)
        speed = np.abs(rng.normal(0, 4.0, (b, k)))
        det = np.stack([self.detector.detect(rng, kp_uv[i], kp_z[i], speed[i], occ[i]) for i in range(b)])
        bodies = {"global_orient": orient.numpy(), "body_pose": params.body_pose.numpy(), "transl": transl,
                  "shape": params.shape.numpy()}
        return det, bodies, cam[:, :4]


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


def train_lifter(train: LifterData, val: LifterData | None, out: Path, cfg: LifterTrainConfig,
                 checkpoint: Path | None = None, model=None) -> KeypointLifter:
    """Trains on ``train``'s detections and, for a share ``cfg.turned`` of each batch, on new
    views of its bodies (``TurnedViews``, posed by ``model``, by default Anny's fitting body).
    Keeps the weights with the lowest loss on ``val``'s detections (the last ones without it)."""
    rot, shape = _targets(train.bodies)
    x = torch.as_tensor(train.features)
    views = TurnedViews(train, model, cfg.mirrored, cfg.layout) if cfg.turned > 0 else None
    turned = int(round(cfg.batch * cfg.turned))
    state = TrainState(cfg.seed)
    net = KeypointLifter(x.shape[1], rot.shape[1] - 1, shape.shape[1], layout=cfg.layout)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    run = dict(asdict(cfg), data=data_fingerprint([x.numpy(), rot.numpy(), shape.numpy(), train.cameras]))
    if val is not None:
        xv = torch.as_tensor(val.features)
        rv, sv = _targets(val.bodies)

    def loss_fn(rng: np.random.Generator) -> torch.Tensor:
        idx = rng.integers(0, len(x), cfg.batch)
        xb, rb, sb = x[idx], rot[idx], shape[idx]
        if views is not None and turned > 0:
            det, bt, cams = views.sample(rng, idx[:turned])
            xt, (rt, st) = keypoint_features(det, cams), _targets(bt)
            xb, rb, sb = (torch.cat([torch.as_tensor(a), c[turned:]]) for a, c in ((xt, xb), (rt, rb), (st, sb)))
        return _loss(net, xb, rb, sb, cfg)[0]

    def validate() -> dict[str, float]:
        with torch.no_grad():
            vloss, pred = _loss(net, xv, rv, sv, cfg)
            angle = torch.rad2deg(roma.rotmat_geodesic_distance(pred, rv))
        return {"val": vloss.item(), "val_root_deg": angle[:, 0].mean().item(),
                "val_joint_deg": angle[:, 1:].mean().item()}

    train_network(net, opt, state, loss_fn, what="lifter", iterations=cfg.iterations, lr=cfg.lr,
                  report_every=cfg.validate_every, run_config=run, checkpoint=checkpoint,
                  validate=validate if val is not None else None,
                  on_best=lambda step, best: net.save(out, step=step, val=best, **asdict(cfg)))
    if val is None:
        net.save(out, step=state.step, **asdict(cfg))
    return load_lifter(out)


def load_lifter_data(folder: str | Path, layout: str = "body25") -> LifterData:
    """Every frame of a split folder with ground truth: its detections' features (keypoints of
    ``layout``), body and camera."""
    from vistracker_ros.data.behave import BehaveSequence

    roots = sorted(p.parent for p in Path(folder).glob("*/gt.json"))
    if not roots:
        raise FileNotFoundError(f"{folder}: no sequence folders with gt.json")
    feats, bodies, cameras = [], [], []
    for n, root in enumerate(roots, 1):
        seq = BehaveSequence(root)
        gt = seq.ground_truth()
        by_name = {f.name: f for f in gt.frames if f.valid and f.body is not None}
        keep = [i for i, name in enumerate(seq.frames) if name in by_name]
        feats.append(keypoint_features(seq.keypoints(layout)[keep], seq.intrinsics))
        bodies.append(gt.stacked_body([by_name[seq.frames[i]] for i in keep]))
        k = seq.intrinsics
        cameras.append(np.tile([k.fx, k.fy, k.cx, k.cy, k.width, k.height], (len(keep), 1)))
        print(f"\r[{n}/{len(roots)}] {root.name}", end="", flush=True)
    print()
    return LifterData(np.concatenate(feats), {k: np.concatenate([b[k] for b in bodies]) for k in bodies[0]},
                      np.concatenate(cameras))
