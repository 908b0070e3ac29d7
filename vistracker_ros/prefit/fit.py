"""SMPL-T prefit (paper Sec. 3.2, Eq. 1): one body, one shape, camera-space translation
that stays consistent over the sequence; and CHORE's per-frame fixed-depth baseline.

Eq. 1 for the configured body model (Anny here; the paper's weights are for SMPL):

    L = λ_J Σ_i Σ_k c_ik ρ(π(J_ik) − j_ik)        confidence-weighted robust reprojection
      + λ_prior Σ_i P(θ_i)                        pose prior (prior.py)
      + λ_a Σ_i ‖H_i − 2H_{i+1} + H_{i+2}‖²       vertex acceleration
      + λ_θ Σ_i ‖θ_i − θ_i^0‖²                    deviation from the per-frame initialisation

ρ is Geman–McClure on pixel residuals measured at a 640-pixel-wide image scale, so the
weights do not depend on the resolution. The per-frame initialisation (FrankMocap in the
paper, not available here) is the keypoint lifter (lifter.py) placed on the keypoints by
least squares; without a lifter, an optimisation from the prior's mean pose started at
the depth that makes the body's neck–hip length match the 2D one.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
import roma
import torch

from vistracker_ros.body import BodyModel, BodyParams, ShapedBody, ShapedOutput, scale_body
from vistracker_ros.body.layouts import layout_names
from vistracker_ros.errors import PrefitError
from vistracker_ros.fitting import Term, energy, geman_mcclure, hat_basis, optimise, smooth_track
from vistracker_ros.geometry import CameraIntrinsics, project
from vistracker_ros.prefit.ground import (find_floor, floor_scale, foot_indices, foot_keypoint_height, seated,
                                          torso_directions)
from vistracker_ros.prefit.prior import PosePrior

if TYPE_CHECKING:
    from vistracker_ros.prefit.lifter import KeypointLifter
    from vistracker_ros.prefit.silhouette import Silhouettes

__all__ = ["PrefitConfig", "carry_untrusted", "feet_seen", "fit_fixed_depth", "fit_sequence", "initialise", "lift", "person_in_view"]


@dataclass
class PrefitConfig:
    """Weights and schedules of the prefit (see the module docstring and the README's table
    of Eq. 1's weights, with the validation figures that chose them)."""

    layout: str = "body25"
    min_confidence: float = 0.2
    sigma_px: float = 25.0          # Geman–McClure scale, pixels at 640 px width
    w_keypoints: float = 1.0
    w_prior: float = 2.0             # val CD w=10: 10.00 at 0.5, 10.04 at 2, 10.17 at 8
    w_accel: float = 2.0e4           # on metres² per frame², vertex mean; val: 10.60 at 5e3, 10.13 at 8e4
    w_init: float = 10.0             # keeps the lifter's pose (val CD w=10: 10.28 at 50, 10.11 at 20, 10.04 at 10)
    w_depth: float = 10.0            # per-frame fit: relative depth deviation from the PnP estimate
    init_iterations: int = 60        # per-frame refinement: the mean-pose start and the fixed-depth baseline
    lifter_iterations: int = 0       # per-frame refinement after the lifter (it overfits the 2D noise)
    sequence_iterations: int = 300   # loss evaluations of the sequence fit
    sequence_optimiser: str = "lbfgs"  # "lbfgs" or "adam"; see fit_sequence
    lr: float = 0.03                 # Adam's (per-frame fits, windows); L-BFGS line-searches its own
    fixed_depth: float = 2.2         # CHORE's depth, metres
    smooth_init_frames: int = 15     # half-width of the filter over the initial translations
    refine_shape: bool = False       # batch CD w=10, val 5.30 → 5.15 cm, test 6.35 → 6.46 (w=1 better on both)
    window_lr: float = 0.02          # windowed with Adam: a window's few steps from a fresh Adam shake the frames at lr
    warm_step: float = 1.0           # windowed: step size of the frames fitted before, relative to new ones (Adam: 0.3)
    multiscale: bool = False         # pose and translation offsets on hat functions at 1, 2, 4, … frames (fitting.hat_basis)
    window_multiscale: bool = True   # the same in the windows (val CD w=10 6.76 → 6.28 at 60 evaluations)
    w_ground: float = 3000.0         # the floor term (ground.py), on metres² after Geman–McClure; 0: off.
    #                                  val CD w=10: 6.27 off, 6.18 at 100, 5.94 at 1e3, 5.89 at 3e3, 5.87 at 1e4
    ground_sigma: float = 0.3        # metres: a foot this far off the floor counts only half (val: 0.1, 0.5 the same)
    ground_iterations: int = 60      # batch: evaluations with the floor term after the plain fit (val: 5.94 at 300)
    level_camera: bool = True        # the floor's plane for a camera without roll (ground.fit_ground_plane's level)
    camera_height: float | None = None  # metres above the floor, where known (a robot's TF): fixes the
    #                                     monocular scale (ground.floor_scale); None: unknown
    camera_pitch: float | None = None   # degrees of the optical axis below the horizon, where known (a
    #                                     camera without roll): the floor's normal (ground.find_floor); None: fitted
    w_silhouette: float = 0.0        # the person-mask term (silhouette.py), where masks are given; 0: off
    silhouette_points: int = 200     # body vertices it projects
    silhouette_samples: int = 64     # points on each person mask (half on its outline)
    w_keypoints_off_mask: float = 0.0  # with the mask term: the keypoint term's share in frames whose
    #                                    keypoints do not span their mask (silhouette.keypoints_span_mask)

    @classmethod
    def from_parameters(cls, floor: bool = True, level_camera: bool = True, camera_height: float = 0.0,
                        camera_pitch: float = float("nan"), **fields) -> "PrefitConfig":
        """The configuration for the ``prefit:`` section's (the prefit node's) ``floor``,
        ``level_camera``, ``camera_height`` (metres; 0: unknown) and ``camera_pitch`` (degrees
        below the horizon; NaN: unknown) parameters, with other fields as given."""
        height = float(camera_height or 0.0)
        if not np.isfinite(height) or height < 0:
            raise PrefitError(f"camera_height must be the camera's height above the floor in metres "
                              f"(0: unknown), got {camera_height}")
        pitch = float("nan") if camera_pitch is None else float(camera_pitch)
        if np.isfinite(pitch) and not -90.0 < pitch < 90.0:
            raise PrefitError(f"camera_pitch must be degrees below the horizon in (-90, 90) (NaN: unknown), "
                              f"got {camera_pitch}")
        if np.isfinite(pitch) and not level_camera:
            raise PrefitError("camera_pitch is the pitch of a camera without roll: set level_camera true, "
                              "or leave camera_pitch unknown (NaN)")
        return cls(w_ground=cls.w_ground if floor else 0.0, level_camera=bool(level_camera),
                   camera_height=height or None, camera_pitch=pitch if np.isfinite(pitch) else None, **fields)

    def to_dict(self) -> dict:
        return asdict(self)


class _Problem:
    """Keypoint reprojection for a batch of frames."""

    def __init__(self, model: BodyModel, keypoints: np.ndarray, intrinsics: CameraIntrinsics, cfg: PrefitConfig):
        self.model, self.k, self.cfg = model, intrinsics, cfg
        kp = torch.as_tensor(keypoints, dtype=torch.float32)
        if kp.shape[1:] != (len(layout_names(cfg.layout)), 3):
            raise PrefitError(f"keypoints have shape {tuple(kp.shape)}, layout {cfg.layout} needs "
                             f"(T, {len(layout_names(cfg.layout))}, 3)")
        conf = torch.where(kp[..., 2] >= cfg.min_confidence, kp[..., 2], torch.zeros_like(kp[..., 2]))
        self.uv, self.conf = kp[..., :2], conf
        self.scale = 640.0 / intrinsics.width

    def keypoint_loss(self, output) -> torch.Tensor:
        """(B,) confidence-weighted robust reprojection error."""
        uv = project(self.model.keypoints(output, self.cfg.layout), self.k)
        rho = geman_mcclure((uv - self.uv) * self.scale, self.cfg.sigma_px)
        return (self.conf * rho).sum(1) / self.conf.sum(1).clamp_min(1e-6)


def person_in_view(keypoints: np.ndarray, cfg: PrefitConfig = PrefitConfig()) -> np.ndarray:
    """(T, K, 3) keypoints → (T,) False where no keypoint is confident: no person in view.
    The fits still place a body there (the sequence terms need every frame), but it is a
    guess, and the frame is reported as not tracked."""
    return (np.asarray(keypoints)[..., 2] >= cfg.min_confidence).any(-1)


def _facing(keypoints: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(T,) True where the person faces the camera: their left shoulder/hip is on the image right."""
    score = np.zeros(len(keypoints))
    for a, b in (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip")):
        la, rb = keypoints[:, names.index(a)], keypoints[:, names.index(b)]
        ok = (la[:, 2] > 0) & (rb[:, 2] > 0)
        score += np.where(ok, la[:, 0] - rb[:, 0], 0.0)
    return score >= 0


# The head and torso keypoints hardly move relative to the root: the PnP model points.
_RIGID = ("nose", "neck", "right_shoulder", "left_shoulder", "mid_hip", "right_hip", "left_hip",
          "right_eye", "left_eye", "right_ear", "left_ear")


def _initial_placement(model: BodyModel, keypoints: np.ndarray, k: CameraIntrinsics, layout: str):
    """Per-frame global orientation and root translation.

    A first guess from the neck–hip length (depth) and the left/right order (facing the
    camera or not), refined by OpenCV's iterative PnP on the rigid head and torso keypoints
    of the rest body.
    """
    import cv2

    names = layout_names(layout)
    with torch.no_grad():
        rest = model(model.rest_params(1))
        kp3 = model.keypoints(rest, layout)[0].numpy().astype(np.float64)   # root at the origin
    neck, hip = names.index("neck"), names.index("mid_hip")
    torso_m = np.linalg.norm(kp3[neck] - kp3[hip])
    t = len(keypoints)
    conf = keypoints[..., 2] > 0
    torso_px = np.linalg.norm(keypoints[:, neck, :2] - keypoints[:, hip, :2], axis=1)
    ok = conf[:, neck] & conf[:, hip] & (torso_px > 2)
    # Fall back on the height of the visible keypoints (~1.5 m from nose to ankles).
    spans = np.array([np.ptp(kp[c, 1]) if c.sum() > 1 else 0.0 for kp, c in zip(keypoints, conf)])
    depth = np.where(ok, k.fy * torso_m / np.maximum(torso_px, 1e-6), k.fy * 1.5 / np.maximum(spans, 1e-6))
    good = np.isfinite(depth) & (depth > 0.3) & (depth < 20) & (ok | (spans > 10))
    depth = np.where(good, depth, np.median(depth[good]) if good.any() else 3.0)
    centre = np.where(conf[:, hip, None], keypoints[:, hip, :2],
                      np.array([np.mean(kp[c, :2], 0) if c.any() else (k.cx, k.cy) for kp, c in zip(keypoints, conf)]))
    transl = np.stack([(centre[:, 0] - k.cx) / k.fx * depth, (centre[:, 1] - k.cy) / k.fy * depth, depth], 1)
    flip = roma.rotvec_to_rotmat(torch.tensor([np.pi, 0.0, 0.0], dtype=torch.float64))
    turn = roma.rotvec_to_rotmat(torch.tensor([0.0, np.pi, 0.0], dtype=torch.float64))
    facing = _facing(keypoints, names)
    orient = np.where(facing[:, None, None], flip.numpy(), (flip @ turn).numpy())
    rvecs = np.stack([cv2.Rodrigues(r)[0][:, 0] for r in orient])
    rigid = [names.index(n) for n in _RIGID]
    for i in range(t):
        use = [j for j in rigid if keypoints[i, j, 2] > 0.3]
        if len(use) < 6:
            continue
        found, rvec, tvec = cv2.solvePnP(kp3[use], keypoints[i, use, :2].astype(np.float64), k.matrix(), None,
                                         rvecs[i].copy()[:, None], transl[i].copy()[:, None],
                                         useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if found and 0.3 < tvec[2, 0] < 20:
            rvecs[i], transl[i] = rvec[:, 0], tvec[:, 0]
    return torch.as_tensor(rvecs, dtype=torch.float32), torch.as_tensor(transl, dtype=torch.float32)


def _solve_translation(model: BodyModel, orient: torch.Tensor, pose: torch.Tensor, shape: torch.Tensor,
                       keypoints: np.ndarray, k: CameraIntrinsics, cfg: PrefitConfig) -> torch.Tensor:
    """(T, 3) root translations that best reproject the posed bodies onto the keypoints.

    With the rotations known, u = f·(X + t)_x / (X + t)_z + c becomes linear in t after
    multiplying by the depth, which gives a start; but that form puts the measured pixels
    among the regressors, and their noise biases the depth towards the camera by a share
    that grows with the noise over the body's image size (9 % at 5 m on the benchmark).
    So each frame is then refined on the pixel residuals themselves (robust, scipy).
    """
    from scipy.optimize import least_squares

    with torch.no_grad():
        posed = model(BodyParams(orient, pose, torch.zeros(len(orient), 3), shape))
        x3 = model.keypoints(posed, cfg.layout).numpy().astype(np.float64)  # root at the origin
    out = np.zeros((len(keypoints), 3))
    f_scale = cfg.sigma_px * k.width / 640.0
    for i, (kp, x) in enumerate(zip(keypoints, x3)):
        w = np.where(kp[:, 2] >= cfg.min_confidence, kp[:, 2], 0.0)
        if (w > 0).sum() < 3:
            out[i] = np.nan
            continue
        a = (kp[:, 0] - k.cx) / k.fx
        b = (kp[:, 1] - k.cy) / k.fy
        # t_x − a t_z = a X_z − X_x and t_y − b t_z = b X_z − X_y
        rows = np.concatenate([np.stack([np.ones_like(a), np.zeros_like(a), -a], 1),
                               np.stack([np.zeros_like(b), np.ones_like(b), -b], 1)])
        rhs = np.concatenate([a * x[:, 2] - x[:, 0], b * x[:, 2] - x[:, 1]])
        sw = np.sqrt(np.concatenate([w, w]))
        start = np.linalg.lstsq(rows * sw[:, None], rhs * sw, rcond=None)[0]
        if not 0.3 < start[2] < 20:
            out[i] = start
            continue
        used = w > 0
        xu, uv, sq = x[used], kp[used, :2], np.sqrt(w[used])[:, None]

        def residual(t, xu=xu, uv=uv, sq=sq):
            p = xu + t
            z = np.maximum(p[:, 2:], 1e-3)
            return (((p[:, :2] / z) * (k.fx, k.fy) + (k.cx, k.cy) - uv) * sq).ravel()

        out[i] = least_squares(residual, start, loss="soft_l1", f_scale=f_scale).x
    bad = ~np.isfinite(out).all(1) | (out[:, 2] < 0.3) | (out[:, 2] > 20)
    if bad.all():
        out[:] = (0.0, 0.0, 3.0)
    elif bad.any():
        good = np.flatnonzero(~bad)
        for c in range(3):
            out[bad, c] = np.interp(np.flatnonzero(bad), good, out[good, c])
    return torch.as_tensor(out, dtype=torch.float32)


def lift(lifter: "KeypointLifter", keypoints: np.ndarray, intrinsics: CameraIntrinsics,
         layout: str = "body25") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The lifter's per-frame guess: (T, K, 3) keypoints of ``layout`` → global orientation
    (T, 3) and body pose (T, J, 3) as axis-angle, shapes (T, S). Keypoints of another layout
    than the lifter's are converted to its own first (``body.layouts.convert_keypoints``:
    MediaPipe's 33 → BODY_25)."""
    from vistracker_ros.body.layouts import convert_keypoints
    from vistracker_ros.prefit.lifter import keypoint_features

    if layout != lifter.layout:
        keypoints = convert_keypoints(keypoints, layout, lifter.layout)
    with torch.no_grad():
        r_orient, r_pose, shapes = lifter(torch.as_tensor(keypoint_features(keypoints, intrinsics)))
    return roma.rotmat_to_rotvec(r_orient), roma.rotmat_to_rotvec(r_pose), shapes


def initialise(model: BodyModel, keypoints: np.ndarray, intrinsics: CameraIntrinsics, prior: PosePrior,
               cfg: PrefitConfig = PrefitConfig(), fixed_depth: float | None = None,
               lifter: "KeypointLifter | None" = None, shape: torch.Tensor | None = None) -> BodyParams:
    """Per-frame fit of each frame alone: (T, K, 3) keypoints → T bodies.

    With a ``lifter`` (the learned initialiser) each frame starts from its predicted pose and
    the sequence's mean predicted shape (or ``shape`` (S,), when the body is already known),
    placed by least squares for that shape; without one, from the prior's mean pose and the
    default shape, placed by PnP on the rigid keypoints.
    With ``fixed_depth`` the root stays at that depth and the shape is free per frame, which
    is CHORE's setting (the body's size stands in for its distance).
    """
    problem = _Problem(model, keypoints, intrinsics, cfg)
    t = len(keypoints)
    default = model.default_shape
    if lifter is not None:
        orient0, pose0, shapes = lift(lifter, keypoints, intrinsics, cfg.layout)
        default = (shapes.mean(0) if shape is None else shape).clamp(1e-3, 1 - 1e-3)
        transl0 = _solve_translation(model, orient0, pose0, default.expand(t, -1), keypoints, intrinsics, cfg)
    else:
        orient0, transl0 = _initial_placement(model, keypoints, intrinsics, cfg.layout)
        pose0 = torch.as_tensor(prior.mean).reshape(1, -1, 3).expand(t, -1, -1)
    if fixed_depth is not None:
        transl0 = transl0 * (fixed_depth / transl0[:, 2:3])
    v = {
        "orient": orient0.clone().requires_grad_(True),
        "pose": pose0.clone().requires_grad_(True),
        "xy": transl0[:, :2].clone().requires_grad_(True),
        "z": transl0[:, 2:].clone().requires_grad_(fixed_depth is None),
        "shape": torch.zeros(t, model.shape_dim).requires_grad_(fixed_depth is not None),
    }

    def params() -> BodyParams:
        shape = torch.sigmoid(torch.logit(default.clamp(1e-3, 1 - 1e-3)) + v["shape"])
        return BodyParams(v["orient"], v["pose"], torch.cat([v["xy"], v["z"]], 1), shape)

    z0 = transl0[:, 2:].clone()
    lifted = pose0.clone() if lifter is not None else None

    def loss():
        p = params()
        out = model(p)
        # Size and distance trade off in 2D; the initial placement's depth anchors the distance.
        depth = ((v["z"] - z0) / z0).pow(2)[:, 0]
        terms = (cfg.w_keypoints * problem.keypoint_loss(out) + cfg.w_prior * prior(p.body_pose)
                 + cfg.w_depth * depth)
        if lifted is not None:
            terms = terms + cfg.w_init * ((p.body_pose - lifted) ** 2).sum((1, 2))
        return terms.sum()

    # Orientation and placement first, then the pose with them.
    iterations = cfg.lifter_iterations if lifter is not None and fixed_depth is None else cfg.init_iterations
    v["pose"].requires_grad_(False)
    optimise(v, loss, iterations // 3, cfg.lr)
    v["pose"].requires_grad_(True)
    optimise(v, loss, iterations, cfg.lr)
    return BodyParams(*(x.detach() for x in (params().global_orient, params().body_pose, params().transl, params().shape)))


def carry_untrusted(init: BodyParams, agree: torch.Tensor, seen: np.ndarray, first: int = 0) -> BodyParams:
    """``init`` with each frame from ``first`` on whose keypoints do not span its mask (``agree``
    (T,) bool False) starting where the latest earlier frame starts whose keypoints do and
    are there at all (``seen`` (T,) bool, ``person_in_view``): the lifter reads a collapsed
    skeleton as a small, far body. Without such a frame it keeps its own start."""
    orient, pose, transl = init.global_orient.clone(), init.body_pose.clone(), init.transl.clone()
    good = agree.numpy() & seen
    source = None
    for i in range(len(good)):
        if i >= first and seen[i] and not good[i] and source is not None:
            orient[i], pose[i], transl[i] = orient[source], pose[source], transl[source]
        if good[i]:
            source = i
    return BodyParams(orient, pose, transl, init.shape)


def fit_sequence(model: BodyModel, keypoints: np.ndarray, intrinsics: CameraIntrinsics, prior: PosePrior,
                 cfg: PrefitConfig = PrefitConfig(), init: BodyParams | None = None,
                 log=None, lifter: "KeypointLifter | None" = None, context: BodyParams | None = None,
                 iterations: int | None = None, warm: int = 0,
                 seconds: float | None = None,
                 floor: tuple[np.ndarray, float] | None = None,
                 silhouettes: "Silhouettes | None" = None,
                 extra_terms: list[Term] = ()) -> tuple[BodyParams, dict]:
    """Eq. 1 over a whole sequence (or window): (T, K, 3) keypoints → T bodies sharing one shape.

    Returns the parameters and timings/losses. ``init`` warm-starts (e.g. the previous window).
    ``context``: frames just before these, already fixed (published), that the acceleration
    term continues from, so a window joins its predecessor without a kink.
    ``warm``: the first frames of ``init`` are an earlier fit's solution, which moves in steps
    ``cfg.warm_step`` times those of the others. With Adam, which starts afresh on every call
    and whose first steps are about ``lr`` whatever the gradient, 0.3 keeps it from shaking
    a solution that was already settled; L-BFGS scales its own steps (1).
    ``cfg.sequence_optimiser``: L-BFGS by default. The acceleration term ties each frame to
    its neighbours, so first-order steps spread a correction along the sequence slowly: 150
    Adam steps stopped 1.1 cm of CD w=10 short of 150 L-BFGS evaluations on the hardest test
    sequences, and in the windows (18 evaluations) L-BFGS halved Adam's seam steps.
    ``seconds``: a time bound on the optimisation (a live window's budget), besides ``iterations``.
    ``floor``: (unit normal pointing up (3,), offset) of the floor plane, for the floor term
    (``cfg.w_ground``) from the first evaluation on (the windows, whose plane comes from the
    frames before). Without it, a fit with the feet seen in 10 frames or more fits the plane
    to those frames' feet after ``iterations`` and goes on with the term for
    ``cfg.ground_iterations``.
    ``silhouettes``: the frames' person (and object) masks, for the person-mask term
    (``cfg.w_silhouette``; silhouette.py).
    ``extra_terms``: more terms of (params, shaped body, its output), as Eq. 1's (the joint
    optimisation's body stage adds SIF-Net's human field so, Eq. 3).
    ``info["feet"]``: (T, F, 3) the fitted feet keypoints (metres, camera frame), and
    ``info["torso"]``: (T, 3) the torso directions (``ground.torso_directions``), for a plane.
    ``cfg.multiscale``: the pose and translation offsets are coefficients of ``fitting.hat_basis``,
    which spreads a correction along the frames in one step (the windows' few evaluations).
    """
    t0 = time.perf_counter()
    if init is None:
        init = initialise(model, keypoints, intrinsics, prior, cfg, lifter=lifter)
        if silhouettes is not None and cfg.w_silhouette > 0:
            init = carry_untrusted(init, silhouettes.keypoints_agree, person_in_view(keypoints, cfg))
        if cfg.smooth_init_frames > 0:
            init = BodyParams(init.global_orient, init.body_pose, smooth_track(init.transl, cfg.smooth_init_frames),
                              init.shape)
    t_init = time.perf_counter() - t0
    problem = _Problem(model, keypoints, intrinsics, cfg)
    shape0 = init.shape.mean(0).clamp(1e-3, 1 - 1e-3)
    # Each frame moves from its start by step × the optimised offset, so a step size per frame.
    step = torch.ones(len(keypoints), 1)
    step[:warm] = cfg.warm_step
    basis = hat_basis(len(keypoints)) if cfg.multiscale else None
    # The joint rotations and the translation move on the basis; the root's rotation per
    # frame (windowed, val CD w=10: 6.28 cm so, 6.44 with it on the basis too, 6.74 with
    # only the root and translation on it).
    n = len(keypoints) if basis is None else basis.shape[1]
    v = {
        "orient": torch.zeros_like(init.global_orient).requires_grad_(True),
        "pose": torch.zeros(n, *init.body_pose.shape[1:]).requires_grad_(True),
        "transl": torch.zeros(n, 3).requires_grad_(True),
        # From the mean lifted shape, refined with the poses unless cfg.refine_shape is off.
        "shape": torch.logit(shape0).clone().requires_grad_(cfg.refine_shape),
    }
    pose0 = init.body_pose.clone()
    # The model's form for one shape (Anny: 4× cheaper steps), built once unless it is refined.
    fixed = None if cfg.refine_shape else model.shaped(shape0)

    def pose(p: BodyParams) -> tuple[ShapedBody, ShapedOutput]:
        body = fixed if fixed is not None else model.shaped(p.shape[0])
        return body, body(p.global_orient, p.body_pose, p.transl)

    before = None
    if context is not None:
        with torch.no_grad():
            before = pose(context)[1].motion

    def offset(name: str) -> torch.Tensor:
        x = v[name]
        if basis is not None and name != "orient":
            x = (basis @ x.flatten(1)).reshape(len(keypoints), *x.shape[1:])
        return step.reshape(-1, *[1] * (x.dim() - 1)) * x

    def params() -> BodyParams:
        shape = torch.sigmoid(v["shape"]).expand(len(keypoints), -1)
        return BodyParams(init.global_orient + offset("orient"), init.body_pose + offset("pose"),
                          init.transl + offset("transl"), shape)

    def acceleration(p: BodyParams, body: ShapedBody, out: ShapedOutput) -> torch.Tensor | None:
        h = out.motion if before is None else torch.cat([before, out.motion])
        return body.acceleration(h).sum() if len(h) > 2 else None

    # Eq. 1, each term of (p, body, out) with its weight.
    trust = torch.ones(len(keypoints))
    if silhouettes is not None and cfg.w_silhouette > 0:
        trust = torch.where(silhouettes.keypoints_agree, 1.0, cfg.w_keypoints_off_mask)
    eq1 = [
        Term("keypoints", cfg.w_keypoints, lambda p, body, out: (trust * problem.keypoint_loss(out)).sum()),
        Term("prior", cfg.w_prior, lambda p, body, out: prior(p.body_pose).sum()),
        Term("init", cfg.w_init, lambda p, body, out: ((p.body_pose - pose0) ** 2).sum((1, 2)).sum()),
        Term("acceleration", cfg.w_accel, acceleration),
    ]
    if silhouettes is not None and cfg.w_silhouette > 0:
        from vistracker_ros.prefit.silhouette import body_point_indices

        index = body_point_indices(len(model.vertex_parts), cfg.silhouette_points)
        eq1.append(Term("silhouette", cfg.w_silhouette, lambda p, body, out: silhouettes.loss(
            project(body.points(out, index), intrinsics), cfg.sigma_px).sum()))
    eq1 += list(extra_terms)
    feet = foot_indices(cfg.layout)

    def loss_with(plane):
        terms = eq1 if plane is None or cfg.w_ground <= 0 else eq1 + [Term(
            "floor", cfg.w_ground,
            lambda p, body, out: _floor_term(model.keypoints(out, cfg.layout), plane, cfg.ground_sigma, cfg.layout))]

        def loss():
            p = params()
            return energy(terms, p, *pose(p))
        return loss

    final = optimise(v, loss_with(floor), cfg.sequence_iterations if iterations is None else iterations, cfg.lr,
                      cfg.sequence_optimiser, seconds)
    info = {"seconds_init": t_init}
    seen = feet_seen(keypoints, cfg)
    if floor is None and cfg.w_ground > 0 and cfg.ground_iterations > 0 and seen.sum() >= 10:
        with torch.no_grad():
            points = model.keypoints(pose(params())[1], cfg.layout).numpy().astype(np.float64)
        try:
            normal, level, inliers = find_floor(points[seen][:, feet], torso_directions(points[seen], cfg.layout),
                                                cfg.level_camera, cfg.camera_pitch)
        except ValueError:  # no plane among the feet (too few frames agree): the plain fit stands
            pass
        else:
            info["ground_plane"] = {"normal": normal.tolist(), "offset": level, "inlier_frames": int(inliers.sum())}
            final = optimise(v, loss_with((normal, level)), cfg.ground_iterations, cfg.lr, cfg.sequence_optimiser)
    p = params()
    out = BodyParams(*(x.detach() for x in (p.global_orient, p.body_pose, p.transl, p.shape)))
    scaled = bool(cfg.camera_height) and "ground_plane" in info
    if scaled:
        k = floor_scale(info["ground_plane"]["offset"], cfg.camera_height,
                        foot_keypoint_height(model, out.shape[0], cfg.layout))
        out = BodyParams.from_numpy(scale_body(model, out.numpy(), k))
        info["ground_plane"]["offset"] *= k
        info["camera_height_scale"] = k
    with torch.no_grad():   # the final body posed once: the fit's own, or the scaled one
        posed = model.shaped(out.shape[0])(out.global_orient, out.body_pose, out.transl) if scaled else pose(p)[1]
        points = model.keypoints(posed, cfg.layout).numpy()
    info["feet"], info["torso"] = points[:, feet], torso_directions(points, cfg.layout)
    info.update({"seconds_total": time.perf_counter() - t0, "final_loss": final})
    if log:
        log(f"prefit: {len(keypoints)} frames in {info['seconds_total']:.1f} s (initialisation {t_init:.1f} s)")
    return out, info


def feet_seen(keypoints: np.ndarray, cfg: PrefitConfig = PrefitConfig()) -> np.ndarray:
    """(T, K, 3) keypoints → (T,) True where a foot keypoint is detected: the frames whose
    fitted feet may place the floor plane. Elsewhere the feet are the fit's guess, and a run
    of frames without a person (one guessed body, its feet in one spot) would outvote the floor."""
    return person_in_view(np.asarray(keypoints)[:, foot_indices(cfg.layout)], cfg)


def _floor_term(keypoints: torch.Tensor, plane: tuple[np.ndarray, float], sigma: float, layout: str) -> torch.Tensor:
    """The floor term (ground.py): (T, K, 3) keypoints of ``layout`` (metres) → Σ over frames
    of the lowest foot's squared height over the plane, robust (Geman–McClure at ``sigma``
    metres: a jump or a lifted foot costs at most σ²). Where the body sits (``ground.seated``)
    its feet may hang above the floor, and only a foot below it counts."""
    normal, offset = plane
    height = (keypoints[:, foot_indices(layout)] @ torch.as_tensor(normal, dtype=keypoints.dtype) - offset).min(1).values
    cost = geman_mcclure(height[:, None], sigma)
    hanging = torch.as_tensor(seated(keypoints.detach().numpy(), normal, layout)) & (height > 0)
    return torch.where(hanging, torch.zeros_like(cost), cost).sum()


def fit_fixed_depth(model: BodyModel, keypoints: np.ndarray, intrinsics: CameraIntrinsics, prior: PosePrior,
                    cfg: PrefitConfig = PrefitConfig(), lifter: "KeypointLifter | None" = None) -> BodyParams:
    """The CHORE-style baseline: every frame alone, root depth fixed, body size free; from the
    same per-frame initialisation as SMPL-T, so the comparison is about translation alone."""
    return initialise(model, keypoints, intrinsics, prior, cfg, fixed_depth=cfg.fixed_depth, lifter=lifter)
