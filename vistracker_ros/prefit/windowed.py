"""SMPL-T on a stream: Eq. 1 over overlapping windows, warm-started from the previous one.

Every ``stride`` new frames the latest ``window`` frames are fitted: frames seen before
start from the previous window's solution, new frames from the per-frame initialisation,
and the two frames published just before the window enter the acceleration term as
fixed context, so consecutive windows join without a kink. A window's few evaluations
(ITERATIONS) do not converge it frame by frame, so its pose and translation offsets live
on a multiscale basis (``PrefitConfig.window_multiscale``). A frame is published when it
leaves the window, ``window`` frames after it arrived. One shape serves the whole stream:
the mean of the lifter's per-frame shapes over the frames seen, frozen at the first
publication (shape and distance trade off, so a shape from a few frames misplaces all);
with the person-mask term (``PrefitConfig.w_silhouette`` and masks pushed with the
keypoints) the updates before it fit that shape to the masks instead, the first from the
mean of its frames, each later one from the one before.
With a SmoothNet (``smoother``), a frame goes out smoothed over the 64-frame windows around
it (every SMOOTH_STRIDE frames) that lie within what has been fitted: the frames published
before (as fitted, not as smoothed: SmoothNet was trained on fits) and the window's current
solution. A frame leaves the window ``window − stride`` frames before the newest one, so with
the defaults (64 / 16) from three quarters to all of its SmoothNet windows are in reach: close
to the offline smoothing's result, at no added latency.
The floor term (``PrefitConfig.w_ground``) pulls each window's lowest feet to one floor
plane, fitted after every update to the feet of the frames fitted so far (the last
FLOOR_FRAMES of them), once a whole window has been; the first windows go without it.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import replace

import numpy as np
import torch

from vistracker_ros.body import BodyModel, BodyParams, scale_body
from vistracker_ros.errors import PrefitError
from vistracker_ros.fitting import smooth_track
from vistracker_ros.geometry import CameraIntrinsics
from vistracker_ros.prefit.fit import (PrefitConfig, carry_untrusted, feet_seen, fit_sequence, initialise, lift,
                                      person_in_view)
from vistracker_ros.prefit.ground import find_floor, floor_scale, foot_keypoint_height
from vistracker_ros.prefit.prior import PosePrior
from vistracker_ros.prefit.silhouette import Silhouettes
from vistracker_ros.runtime.stage import Dropped
from vistracker_ros.smoothnet import SmoothNet, smooth_body

__all__ = ["ITERATIONS", "NO_PERSON", "STRIDE", "WINDOW", "PrefitStream", "PrefitWindower", "fit_windowed"]

# The defaults of the windowed fit (the prefit node and config/vistracker.yaml start from them):
# frames per window, new frames per update, loss evaluations per update (60 keep an update
# under 0.5 s on 2 cores).
WINDOW, STRIDE, ITERATIONS = 64, 16, 60
# Published frames whose feet the floor plane is fitted to (30 s at 30 frames/s): a static
# camera sees one floor, and a bounded history keeps the plane's RANSAC cheap.
FLOOR_FRAMES = 900
# With a known camera height, the stream's body is rescaled when a refitted floor is off by
# more than this (relative): the first fit sets the scale; later refits move it by less.
RESCALE_TOLERANCE = 0.02
# The online SmoothNet's windows start every this many frames: the 64 windows of an update at a
# stride of 1 cost 120 ms at one thread, and a stride of 4 moves the smoothed bodies of the test
# split's windowed fits by 1.2–2.6 mm from it at a quarter of that.
SMOOTH_STRIDE = 4


def _cat(parts: list[BodyParams]) -> BodyParams:
    return BodyParams(*(torch.cat([getattr(p, k) for p in parts]) for k in ("global_orient", "body_pose", "transl",
                                                                           "shape")))


def _rows(p: BodyParams, sl: slice) -> BodyParams:
    return BodyParams(p.global_orient[sl], p.body_pose[sl], p.transl[sl], p.shape[sl])


def check_window(window: int, stride: int, iterations: int, max_update_seconds: float | None) -> None:
    """The windowed fit's settings, or a PrefitError naming the one out of range."""
    if not 0 < stride <= window:
        raise PrefitError(f"prefit stride {stride} must lie in (0, window {window}]")
    if iterations < 1:
        raise PrefitError(f"prefit iterations {iterations} must be at least 1")
    if max_update_seconds is not None and not max_update_seconds > 0:
        raise PrefitError(f"prefit max_update_seconds {max_update_seconds} must be positive (None: no bound)")


class PrefitWindower:
    """``push(keypoints (K, 3), silhouette)`` → the frames published by it, as (index,
    BodyParams of one row). ``silhouette``: the frame's masks (a one-frame ``Silhouettes``)
    for the person-mask term, or None (no term for that frame).

    ``max_update_seconds``: stop an update's fit at this time, even before its ``iterations``
    evaluations (None: evaluations alone bound it, and the output does not depend on speed).
    ``smoother``: the body SmoothNet the published frames go through (None: as fitted).
    """

    def __init__(self, model: BodyModel, intrinsics: CameraIntrinsics, prior: PosePrior,
                 cfg: PrefitConfig = PrefitConfig(), lifter=None, window: int = WINDOW, stride: int = STRIDE,
                 iterations: int = ITERATIONS, max_update_seconds: float | None = None,
                 smoother: SmoothNet | None = None) -> None:
        check_window(window, stride, iterations, max_update_seconds)
        self.model, self.k, self.prior, self.cfg, self.lifter = model, intrinsics, prior, cfg, lifter
        self.smoother = smoother
        self.history: BodyParams | None = None   # the last smoother.window − 1 published frames, as fitted
        # The stream keeps one shape (above), so the windows never refine it; their floor plane
        # comes from the frames before (below), not from a second fit of their own.
        self._window_cfg = replace(cfg, lr=cfg.window_lr, multiscale=cfg.window_multiscale, refine_shape=False,
                                   ground_iterations=0)
        self.window, self.stride, self.iterations = window, stride, iterations
        # A live stream's bound on an update: the fit stops there, before its evaluations run out.
        self.max_update_seconds = max_update_seconds
        self.keypoints: list[np.ndarray] = []    # frames not yet published
        self.silhouettes: list[Silhouettes | None] = []  # their masks, where the term is on
        self.solution: BodyParams | None = None  # for the leading frames of `keypoints`
        self.context: BodyParams | None = None   # the last two published frames
        self.shape: torch.Tensor | None = None
        self._shape_sum, self._shape_frames = None, 0
        self._shape_fitted = False  # fitted to the masks (then no longer the lifters' mean)
        self.published = 0
        self.update_seconds: list[float] = []
        # Each frame's (F, 3) feet (metres) and (3,) torso direction, for the floor's plane.
        self._published_feet: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=FLOOR_FRAMES)
        self._solution_feet: tuple[np.ndarray, np.ndarray] | None = None      # (T, F, 3), (T, 3) of `solution`
        self.floor: tuple[np.ndarray, float] | None = None                     # (normal, offset)

    def push(self, keypoints: np.ndarray, silhouette: Silhouettes | None = None) -> list[tuple[int, BodyParams]]:
        self.keypoints.append(np.asarray(keypoints, np.float64))
        self.silhouettes.append(silhouette if self.cfg.w_silhouette > 0 else None)
        fitted = 0 if self.solution is None else len(self.solution.transl)
        if len(self.keypoints) - fitted < self.stride:
            return []
        self._update()
        if len(self.keypoints) < self.window:
            return []
        return self._publish(self.stride)

    def flush(self) -> list[tuple[int, BodyParams]]:
        """Fit what is left and publish all of it (end of stream)."""
        fitted = 0 if self.solution is None else len(self.solution.transl)
        if len(self.keypoints) > fitted:
            self._update()
        return self._publish(len(self.keypoints))

    def _update(self) -> None:
        t0 = time.perf_counter()
        kp = np.stack(self.keypoints)
        fitted = 0 if self.solution is None else len(self.solution.transl)
        silhouettes = Silhouettes.cat(self.silhouettes)
        seen = person_in_view(kp, self.cfg)
        if self.published == 0 and not self._shape_fitted:  # the shape is still the running mean
            if self.lifter is not None:
                shapes = lift(self.lifter, kp[fitted:], self.k, self.cfg.layout)[2]
                # Frames with no person, or whose keypoints collapsed, say nothing of the shape.
                usable = torch.as_tensor(seen[fitted:])
                if silhouettes is not None:
                    usable = usable & silhouettes.keypoints_agree[fitted:]
                if usable.any():
                    shapes = shapes[usable]
            else:
                shapes = self.model.default_shape.expand(len(kp) - fitted, -1)
            added = shapes.sum(0, keepdim=True)
            self._shape_sum = added if self._shape_sum is None else self._shape_sum + added
            self._shape_frames += len(shapes)
            self.shape = self._shape_sum / self._shape_frames
        # New frames are placed for the stream's shape: placed for their own, their depths
        # would disagree with the frames before them by the size difference.
        new = initialise(self.model, kp[fitted:], self.k, self.prior, self.cfg, lifter=self.lifter,
                         shape=self.shape[0])
        if silhouettes is not None:  # frames whose keypoints collapsed start from one before them
            start = new if self.solution is None else _cat([self.solution, new])
            new = _rows(carry_untrusted(start, silhouettes.keypoints_agree, seen, first=fitted), slice(fitted, None))
        # New frames' depths from their keypoints alone are noisy: filter them with the frames before.
        track = new.transl if self.solution is None else torch.cat([self.solution.transl, new.transl])
        transl = smooth_track(track, self.cfg.smooth_init_frames)[-len(new.transl):]
        new = BodyParams(new.global_orient, new.body_pose, transl, self.shape.expand(len(new.transl), -1))
        init = new if self.solution is None else _cat([BodyParams(self.solution.global_orient, self.solution.body_pose,
                                                                  self.solution.transl,
                                                                  self.shape.expand(fitted, -1)), new])
        left = None if self.max_update_seconds is None else self.max_update_seconds - (time.perf_counter() - t0)
        # Until the shape is frozen, the masks fit it.
        fit_shape = silhouettes is not None and self.published == 0
        cfg = replace(self._window_cfg, refine_shape=True) if fit_shape else self._window_cfg
        self.solution, info = fit_sequence(self.model, kp, self.k, self.prior, cfg, init=init,
                                           context=self.context, iterations=self.iterations, warm=fitted,
                                           seconds=left, floor=self.floor, silhouettes=silhouettes)
        if fit_shape:
            self.shape, self._shape_fitted = self.solution.shape[:1], True
        # Feet the detector did not see are the fit's guess: kept as NaN, left out of the plane.
        self._solution_feet = (np.where(feet_seen(kp, self.cfg)[:, None, None], info["feet"], np.nan), info["torso"])
        self._fit_floor()
        self.update_seconds.append(time.perf_counter() - t0)

    def _fit_floor(self) -> None:
        """Refit the floor plane to the feet of the frames fitted so far, once a window's worth
        of them (a stride's, with the camera's pitch known) has its feet seen."""
        if self.cfg.w_ground <= 0:
            return
        feet, torso = self._solution_feet
        if self._published_feet:
            feet = np.concatenate([np.stack([f for f, _ in self._published_feet]), feet])
            torso = np.concatenate([np.stack([t for _, t in self._published_feet]), torso])
        seen = np.isfinite(feet).all((1, 2))
        # A fitted plane waits for a window of feet; with the pitch known only its height is
        # fitted, from the first update on, so that a known camera height rescales the stream
        # before its first frame goes out (later, frames already out would keep the old scale:
        # on test000 16 of them at 1.3 times, CD w=10 20.67 cm against 4.28 for the batch fit).
        if seen.sum() < (self.stride if self.cfg.camera_pitch is not None else self.window):
            return
        try:
            normal, offset, _ = find_floor(feet[seen].astype(np.float64), torso[seen].astype(np.float64),
                                           self.cfg.level_camera, self.cfg.camera_pitch)
        except ValueError:  # no plane among these feet: keep the one before, if any
            return
        if self.cfg.camera_height:
            k = floor_scale(offset, self.cfg.camera_height,
                            foot_keypoint_height(self.model, self.shape[0], self.cfg.layout))
            if abs(k - 1.0) > RESCALE_TOLERANCE:
                self._rescale(k)
                offset *= k
        self.floor = (normal, offset)

    def _rescale(self, k: float) -> None:
        """The stream's body k times larger and farther (``body.scale_body``): the shape, frozen
        from here on, the frames not yet published, the two before them and their feet. Frames
        already published keep the scale they went out with."""
        one = {key: v[:1] for key, v in self.solution.numpy().items()}
        self.shape = torch.as_tensor(scale_body(self.model, one, k)["shape"][:1])
        self._shape_fitted = True  # no longer the lifters' running mean, which has the old scale

        def scaled(p: BodyParams) -> BodyParams:
            return BodyParams(p.global_orient, p.body_pose, p.transl * k, self.shape.expand(len(p.transl), -1))

        self.solution = scaled(self.solution)
        if self.context is not None:
            self.context = scaled(self.context)
        if self.history is not None:   # the smoother's input stays one track, as the context does
            self.history = scaled(self.history)
        feet, torso = self._solution_feet
        self._solution_feet = (feet * k, torso)
        self._published_feet = deque(((f * k, t) for f, t in self._published_feet), maxlen=self._published_feet.maxlen)

    def _publish(self, count: int) -> list[tuple[int, BodyParams]]:
        count = min(count, len(self.keypoints))
        if count == 0:
            return []
        done = _rows(self.solution, slice(0, count))
        shown = done if self.smoother is None else self._smoothed(count)
        out = [(self.published + i, _rows(shown, slice(i, i + 1))) for i in range(count)]
        if self.smoother is not None:
            kept = done if self.history is None else _cat([self.history, done])
            self.history = _rows(kept, slice(-(self.smoother.window - 1), None))
        self.context = _rows(done if self.context is None else _cat([self.context, done]), slice(-2, None))
        self.solution = _rows(self.solution, slice(count, None))
        feet, torso = self._solution_feet
        self._published_feet.extend(zip(feet[:count], torso[:count]))
        self._solution_feet = (feet[count:], torso[count:])
        self.keypoints = self.keypoints[count:]
        self.silhouettes = self.silhouettes[count:]
        self.published += count
        return out

    def _smoothed(self, count: int) -> BodyParams:
        """The first ``count`` frames of the solution through SmoothNet: the windows (every
        SMOOTH_STRIDE frames) that hold one of them and lie within the published history and the
        solution are averaged (``smooth_sequence``), so the history's window − 1 frames are all
        that can reach them."""
        track = self.solution if self.history is None else _cat([self.history, self.solution])
        first = 0 if self.history is None else len(self.history.transl)
        return _rows(smooth_body(self.smoother, track, SMOOTH_STRIDE), slice(first, first + count))


# The one reason the stream gives a frame no body (runtime.Dropped).
NO_PERSON = "no person in view"


class PrefitStream:
    """The windowed prefit as an online stage (``runtime.OnlineStage``): push a frame's
    ``(keypoints (K, 3), intrinsics)`` with its stamp, or ``(keypoints, intrinsics, person
    mask, object mask)`` ((H, W) bool each, or None) for the person-mask term where
    ``cfg.w_silhouette`` > 0, get ``(stamp, BodyParams of one row)`` for the frames that left
    the window. A frame with no keypoint above ``min_confidence``
    is fitted with the others (the acceleration term needs every frame) but comes out as
    ``Dropped(NO_PERSON)``: its body is a guess. New intrinsics end the stream there (its
    frames are flushed) and start a new one; ``on_restart`` hears of it.
    """

    def __init__(self, model: BodyModel, prior: PosePrior, cfg: PrefitConfig = PrefitConfig(), lifter=None,
                 window: int = WINDOW, stride: int = STRIDE, iterations: int = ITERATIONS,
                 max_update_seconds: float | None = None, on_restart=None, smoother: SmoothNet | None = None) -> None:
        check_window(window, stride, iterations, max_update_seconds)  # now, rather than at the first frame
        self._args = (model, prior, cfg, lifter, window, stride, iterations, max_update_seconds, smoother)
        self.cfg, self.on_restart = cfg, on_restart
        self.windower: PrefitWindower | None = None
        self._held: list[tuple[int, bool]] = []  # (stamp, person in view) of the frames in the windower

    @property
    def pending(self) -> int:
        return len(self._held)

    def push(self, stamp_ns: int, inputs: tuple) -> list:
        keypoints, k, *masks = inputs
        out = []
        if self.windower is not None and self.windower.k != k:
            if self.on_restart is not None:
                self.on_restart("camera intrinsics changed: the fit starts over")
            out = self.flush()
        if self.windower is None:
            model, prior, cfg, lifter, window, stride, iterations, seconds, smoother = self._args
            self.windower = PrefitWindower(model, k, prior, cfg, lifter, window, stride, iterations, seconds, smoother)
        self._held.append((stamp_ns, bool(person_in_view(np.asarray(keypoints)[None], self.cfg)[0])))
        person, obj = masks if masks else (None, None)
        silhouette = (Silhouettes([person], [obj], self.cfg.silhouette_samples,
                                  keypoints=np.asarray(keypoints)[None], layout=self.cfg.layout)
                      if self.cfg.w_silhouette > 0 and person is not None else None)
        return out + self._ready(self.windower.push(keypoints, silhouette))

    def flush(self) -> list:
        if self.windower is None:
            return []
        out = self._ready(self.windower.flush())
        self.windower = None
        return out

    def _ready(self, frames: list[tuple[int, BodyParams]]) -> list:
        out = []
        for _, params in frames:
            stamp, seen = self._held.pop(0)
            out.append((stamp, params if seen else Dropped(NO_PERSON)))
        return out


def fit_windowed(model: BodyModel, keypoints: np.ndarray, intrinsics: CameraIntrinsics, prior: PosePrior,
                 cfg: PrefitConfig = PrefitConfig(), lifter=None, window: int = WINDOW, stride: int = STRIDE,
                 iterations: int = ITERATIONS, max_update_seconds: float | None = None,
                 silhouettes: Silhouettes | None = None, smoother: SmoothNet | None = None) -> tuple[BodyParams, dict]:
    """A whole sequence through the windower, as a live stream would go: (T, K, 3) → T bodies,
    and the update count and times (s), with the last floor plane where one was found.
    ``silhouettes``: the T frames' masks, for the person-mask term (``cfg.w_silhouette``);
    ``smoother``: the body SmoothNet over the published frames (``PrefitWindower``)."""
    w = PrefitWindower(model, intrinsics, prior, cfg, lifter, window, stride, iterations, max_update_seconds,
                       smoother)
    frames = []
    for i, kp in enumerate(keypoints):
        frames += w.push(kp, None if silhouettes is None else silhouettes.rows(slice(i, i + 1)))
    frames += w.flush()
    assert [i for i, _ in frames] == list(range(len(keypoints)))
    secs = np.asarray(w.update_seconds)
    info = {"updates": len(secs), "update_seconds_median": float(np.median(secs)),
            "update_seconds_max": float(secs.max())}
    if w.floor is not None:  # the last plane, as the batch fit reports its own
        info["ground_plane"] = {"normal": w.floor[0].tolist(), "offset": w.floor[1]}
    return _cat([p for _, p in frames]), info
