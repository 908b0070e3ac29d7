"""One prefit run on a BEHAVE-layout sequence, as `vistracker prefit` and `vistracker bench prefit` do it."""
from __future__ import annotations

import time

from vistracker_ros.errors import PrefitError
from vistracker_ros.results import FrameResult, Results

__all__ = ["METHODS", "run_prefit", "smooth_results"]

# smplt: Eq. 1 over the whole sequence; windowed: the same over overlapping windows, as
# online; fixed-depth: CHORE's per-frame baseline; per-frame: each frame placed alone by its
# keypoints for the sequence's mean lifted shape (the fit's start; PHOSA-like's human).
# "+smooth" adds SmoothNet to the first two: after the batch fit, and online to the windowed
# one (each frame as it leaves the window, ``PrefitWindower``).
METHODS = ("smplt", "smplt+smooth", "windowed", "windowed+smooth", "fixed-depth", "per-frame")


def run_prefit(seq, method: str = "smplt", frames: int | None = None, init: str = "lifter",
               window: int | None = None, stride: int | None = None, model=None,
               max_update_seconds: float | None = None, silhouette: float = 0.0,
               layout: str = "body25", lifter_path=None, camera_height: float | None = None,
               camera_pitch: float | None = None) -> tuple[Results, dict]:
    """``seq``: a BehaveSequence. Returns its results (bodies only) and timings. A frame with
    no person in view (``fit.person_in_view``) keeps the fit's body but is marked not valid.
    ``window``, ``stride``: the windowed fit's, by default the configuration's (its ``prefit:``
    section, as the prefit node has them), as are its ``iterations``, ``floor`` and ``level_camera``;
    ``max_update_seconds``: its time bound on an update, as a live camera runs it (None: off;
    never the configuration's, so that a benchmark does not depend on the machine's speed).
    ``silhouette`` > 0: the batch and windowed fits also fit the person masks at this weight
    (``prefit.silhouette``), and the shape with them. ``layout``: the keypoints fitted, OpenPose's
    BODY_25 or MediaPipe's 33 landmarks (``BehaveSequence.keypoints``); ``lifter_path``: the
    lifter's weights (None: the packaged BODY_25 lifter, which reads other layouts converted).
    ``camera_height``, ``camera_pitch``: the camera's height above the floor, metres, and its
    optical axis' angle below the horizon, degrees (``seq.camera_height``, ``seq.camera_pitch``
    where the sequence knows them; None: unknown). The height fixes the monocular scale
    (``prefit.ground.floor_scale``), the pitch the floor's normal (``prefit.ground.find_floor``)."""
    from vistracker_ros.body import create_body_model
    from vistracker_ros.config import body_model_config, load_config, stage_parameters
    from vistracker_ros.prefit.fit import PrefitConfig, fit_fixed_depth, fit_sequence, initialise, person_in_view
    from vistracker_ros.prefit.lifter import load_lifter
    from vistracker_ros.prefit.prior import PosePrior
    from vistracker_ros.prefit.windowed import ITERATIONS, STRIDE, WINDOW, fit_windowed
    from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, load_smoothnet, smooth_body

    base, _, smooth = method.partition("+")
    if method not in METHODS:
        raise PrefitError(f"unknown prefit method {method!r}; choose from {', '.join(METHODS)}")
    keypoints = seq.keypoints(layout)[:frames]
    names = seq.frames[:len(keypoints)]
    config = load_config()
    if model is None:
        body_model, body_path = body_model_config(config)
        model = create_body_model(body_model, "fitting_body", body_path)
    section = stage_parameters("prefit", config)
    prior = PosePrior.load()
    cfg = PrefitConfig.from_parameters(section.get("floor", True), section.get("level_camera", True),
                                       camera_height or 0.0, float("nan") if camera_pitch is None else camera_pitch,
                                       layout=layout)
    lifter = load_lifter(lifter_path) if init == "lifter" else None
    silhouettes = None
    if silhouette > 0:
        if base in ("fixed-depth", "per-frame"):
            raise PrefitError(f"the person-mask term (silhouette {silhouette}) is in the smplt and windowed fits, "
                              f"not {base}")
        from dataclasses import replace

        from vistracker_ros.prefit.silhouette import Silhouettes

        cfg = replace(cfg, w_silhouette=silhouette, refine_shape=True)
        masks = [seq.frame(i) for i in range(len(keypoints))]
        silhouettes = Silhouettes([f.person_mask for f in masks], [f.object_mask for f in masks], cfg.silhouette_samples,
                                  keypoints=keypoints, layout=layout)
    t0 = time.perf_counter()
    info: dict = {}
    smoother = load_smoothnet(SMOOTHNET_BODY_PATH) if smooth else None
    if base == "fixed-depth":
        params = fit_fixed_depth(model, keypoints, seq.intrinsics, prior, cfg, lifter)
    elif base == "per-frame":
        params = initialise(model, keypoints, seq.intrinsics, prior, cfg, lifter=lifter)
    elif base == "windowed":
        params, info = fit_windowed(model, keypoints, seq.intrinsics, prior, cfg, lifter,
                                    int(section.get("window", WINDOW)) if window is None else window,
                                    int(section.get("stride", STRIDE)) if stride is None else stride,
                                    int(section.get("iterations", ITERATIONS)), max_update_seconds=max_update_seconds,
                                    silhouettes=silhouettes,
                                    # online, as the prefit node smooths: each frame as it leaves the window
                                    smoother=smoother)
    else:
        params, info = fit_sequence(model, keypoints, seq.intrinsics, prior, cfg, lifter=lifter,
                                    silhouettes=silhouettes)
    if smoother is not None and base != "windowed":
        params = smooth_body(smoother, params)
    info["seconds"] = time.perf_counter() - t0
    info["frames"] = len(names)
    arrays = params.numpy()
    gt = seq.ground_truth()
    results = Results(body_model=model.name, object_category=seq.object_category,
                      object_template=seq.object_template, fps=seq.fps)
    stamps = {f.name: f.stamp_ns for f in gt.frames} if gt else {}
    seen = person_in_view(keypoints, cfg)
    for i, name in enumerate(names):
        stamp = stamps.get(name, int(round(float(name[1:]) * 1e9)))
        results.frames.append(FrameResult(name=name, stamp_ns=stamp, valid=bool(seen[i]),
                                          body={k: arrays[k][i] for k in arrays}))
    return results, info


def smooth_results(results: Results) -> Results:
    """The same results with SmoothNet (the shipped body weights) over their bodies."""
    from vistracker_ros.body import BodyParams
    from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, load_smoothnet, smooth_body

    params = smooth_body(load_smoothnet(SMOOTHNET_BODY_PATH), BodyParams.from_numpy(results.stacked_body()))
    return results.with_bodies(params.numpy())
