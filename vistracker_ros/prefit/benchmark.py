"""`vistracker bench prefit`: SMPL-T and its baselines over a split, scored by the paper's protocol.

Each method's results go to OUT/METHOD/SEQUENCE/results.json (OUT/METHOD+maskW/… with the
person-mask term at weight W; a finished one is not run again, so the benchmark resumes); one worker process per core, one thread each, so the
reported seconds are single-core seconds per sequence.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["run_prefit_benchmark", "format_prefit_table", "seam_step_ratios"]

KEYS = ("smpl_cd_w1", "smpl_cd_w10", "accel", "smpl_v2v_w1", "smpl_v2v_w10")


def seam_step_ratios(transl: np.ndarray, stride: int = 16) -> dict[str, float]:
    """How the root steps (m/frame) across the windower's publication seams, between frames
    k·stride − 1 and k·stride, compare with the others; for a batch fit the same frames, as a
    reference. ``seam_step_ratio``: the largest seam step over the median step of the track.
    People stand and walk, so that median mixes both; ``seam_step_ratio_local``: the largest
    ratio of a seam step to the median step within ``stride`` frames of it."""
    steps = np.linalg.norm(np.diff(np.asarray(transl, float), axis=0), axis=1)
    seams = np.arange(stride - 1, len(steps), stride)
    if not len(seams):
        return {}
    local = [steps[i] / max(np.median(steps[max(i - stride, 0):i + stride + 1]), 1e-9) for i in seams]
    return {"seam_step_ratio": float(steps[seams].max() / max(np.median(steps), 1e-9)),
            "seam_step_ratio_local": float(max(local))}


def method_label(method: str, silhouette: float = 0.0, layout: str = "body25", known_floor: bool = False) -> str:
    """The results folder and report key of ``method`` with the person-mask term at ``silhouette``,
    fitting keypoints of ``layout``, told the floor where ``known_floor``."""
    label = f"{method}+mask{silhouette:g}" if silhouette > 0 else method
    label = f"{label}+floor" if known_floor else label
    return label if layout == "body25" else f"{label}@{layout}"


def _work(args: tuple[str, str, str, int | None, float | None, float, str, str | None, bool]) -> dict:
    import torch

    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.evaluation import evaluate
    from vistracker_ros.prefit.run import run_prefit
    from vistracker_ros.results import save_results

    torch.set_num_threads(1)
    seq_dir, method, out_dir, frames, max_update_seconds, silhouette, layout, lifter, known_floor = args
    out = Path(out_dir)
    done = out / "metrics.json"
    if done.exists():
        return json.loads(done.read_text())
    seq = BehaveSequence(Path(seq_dir))
    base, _, smooth = method.partition("+")
    unsmoothed = out.parent.parent / method_label(base, silhouette, layout, known_floor) / out.name
    if smooth and base != "windowed" and (unsmoothed / "metrics.json").exists():
        # SmoothNet over the batch fit's finished results: the same numbers as refitting, without the
        # refit. The windowed fit smooths each frame as it leaves the window, so it runs again.
        from vistracker_ros.prefit.run import smooth_results
        from vistracker_ros.results import load_results

        t0 = time.perf_counter()
        results = smooth_results(load_results(unsmoothed / "results.json"))
        before = json.loads((unsmoothed / "metrics.json").read_text())
        info = {"seconds": before.get("seconds", 0.0) + time.perf_counter() - t0, "frames": before.get("frames", 0)}
    else:
        results, info = run_prefit(seq, method, frames, max_update_seconds=max_update_seconds, silhouette=silhouette,
                                   layout=layout, lifter_path=lifter, **(seq.known_floor() if known_floor else {}))
    save_results(results, out / "results.json")
    report = evaluate(results, seq.ground_truth())
    doc = {k: report.metrics[k] for k in KEYS} | {k: v for k, v in info.items() if isinstance(v, (int, float))}
    doc |= seam_step_ratios(results.stacked_body()["transl"])
    done.write_text(json.dumps(doc, indent=1))
    return doc


def run_prefit_benchmark(split: Path, out: Path, methods: list[str], sequences: int | None = None,
                         frames: int | None = None, workers: int = 2, progress=print,
                         max_update_seconds: float | None = None, silhouette: float = 0.0,
                         layout: str = "body25", lifter: Path | None = None, known_floor: bool = False) -> dict:
    """Run and score every method on the first ``sequences`` sequences of ``split``.
    ``max_update_seconds``: the windowed methods' time bound on an update (None: off);
    ``silhouette``: the person-mask term's weight (0: off); ``layout``: the keypoints fitted
    (``BehaveSequence.keypoints``); ``lifter``: the lifter's weights (None: the packaged ones);
    ``known_floor``: the fits are told each sequence's camera height and pitch
    (``BehaveSequence.known_floor``); the report's keys are ``method_label``'s."""
    import multiprocessing

    seqs = sorted(p.parent for p in Path(split).glob("*/gt.json"))[:sequences]
    if not seqs:
        raise FileNotFoundError(f"{split}: no sequence folders with gt.json")
    labels = {m: method_label(m, silhouette, layout, known_floor) for m in methods}
    jobs = [(str(s), m, str(out / labels[m] / s.name), frames, max_update_seconds, silhouette, layout,
             None if lifter is None else str(lifter), known_floor) for m in methods for s in seqs]
    report: dict = {"split": str(split), "sequences": [s.name for s in seqs], "methods": {},
                    "max_update_seconds": max_update_seconds, "silhouette": silhouette, "layout": layout,
                    "lifter": None if lifter is None else str(lifter), "known_floor": known_floor}
    per: dict[str, dict] = {m: {} for m in methods}
    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for n, ((seq_dir, m, *_), doc) in enumerate(zip(jobs, pool.imap(_work, jobs)), 1):
            per[m][Path(seq_dir).name] = doc
            progress(f"[{n}/{len(jobs)}] {m} {Path(seq_dir).name}: CD w=1 {doc['smpl_cd_w1']:.2f} cm, "
                     f"w=10 {doc['smpl_cd_w10']:.2f} cm, accel {doc['accel']:.2f}, {doc.get('seconds', 0):.1f} s "
                     f"({time.perf_counter() - t0:.0f} s elapsed)")
    for m in methods:
        docs = list(per[m].values())
        summary = {k: float(np.mean([d[k] for d in docs])) for k in KEYS}
        secs = [d["seconds"] for d in docs if "seconds" in d]
        frames_done = [d["frames"] for d in docs if "frames" in d]
        summary["seconds_per_sequence"] = float(np.mean(secs)) if secs else float("nan")
        summary["seconds_per_300_frames"] = (float(np.sum(secs) / np.sum(frames_done) * 300)
                                             if secs else float("nan"))
        for key in ("seam_step_ratio", "seam_step_ratio_local"):
            seams = [d[key] for d in docs if key in d]
            if seams:
                summary[f"{key}_median"] = float(np.median(seams))
                summary[f"{key}_max"] = float(np.max(seams))
        ups = [d["update_seconds_max"] for d in docs if "update_seconds_max" in d]
        if ups:
            summary["window_update_seconds_max"] = float(np.max(ups))
            summary["window_update_seconds_median"] = float(np.median([d["update_seconds_median"] for d in docs]))
        report["methods"][labels[m]] = {"mean": summary, "per_sequence": per[m]}
    # The same seam figures for the true track: people stop and walk off, so a truthful track
    # has steps far above its median at some seams too.
    from vistracker_ros.data.behave import BehaveSequence

    truth = [t for t in (seam_step_ratios(BehaveSequence(s).ground_truth().stacked_body()["transl"]) for s in seqs)
             if t]  # {} for a sequence shorter than a stride
    if truth:
        report["ground_truth"] = {f"{k}_median": float(np.median([t[k] for t in truth]))
                                  for k in ("seam_step_ratio", "seam_step_ratio_local")}
    return report


def format_prefit_table(report: dict) -> str:
    bound = report.get("max_update_seconds")
    lines = [f"SMPL-T benchmark on {len(report['sequences'])} sequences of {report['split']}"
             + (f", window updates bounded at {bound} s" if bound else ""),
             f"{'method':18s} {'CD w=1':>8s} {'CD w=10':>8s} {'accel':>7s} {'s/300 fr':>9s} {'seam':>6s} "
             f"{'local':>6s} {'update med':>10s} {'update max':>10s}",
             "(seam, local: the median over sequences of seam_step_ratio and seam_step_ratio_local)"]
    for m, v in report["methods"].items():
        s = v["mean"]
        cells = [s.get("seam_step_ratio_median"), s.get("seam_step_ratio_local_median")]
        ups = [s.get("window_update_seconds_median"), s.get("window_update_seconds_max")]
        lines.append(f"{m:18s} {s['smpl_cd_w1']:8.2f} {s['smpl_cd_w10']:8.2f} {s['accel']:7.3f} "
                     f"{s['seconds_per_300_frames']:9.1f} " + " ".join("" if c is None else f"{c:6.2f}" for c in cells)
                     + " " + " ".join("" if u is None else f"{u:10.2f}" for u in ups))
    if "ground_truth" in report:
        g = report["ground_truth"]
        lines.append(f"{'ground truth':18s} {'':8s} {'':8s} {'':7s} {'':9s} {g['seam_step_ratio_median']:6.2f} "
                     f"{g['seam_step_ratio_local_median']:6.2f}")
    return "\n".join(lines)


def real_photo_fit(folder: Path, work: Path, silhouette: float = 0.0) -> dict:
    """The batch prefit on a photograph in the CHORE sample layout (its OpenPose keypoints; no
    intrinsics: the Kinect k1's scaled): the keypoints' reprojection error (median, fraction
    of the person's height) and the IoU of the projected body with the person mask, with the
    person-mask term at weight ``silhouette`` (0: off)."""
    from vistracker_ros.body import BodyParams, create_body_model
    from vistracker_ros.data.behave import single_frame_sequence
    from vistracker_ros.evaluation import mask_height, mask_iou
    from vistracker_ros.geometry import project, silhouette as mesh_silhouette
    from vistracker_ros.prefit.run import run_prefit

    seq = single_frame_sequence(folder, work)
    results, _ = run_prefit(seq, "smplt", silhouette=silhouette)
    model = create_body_model(results.body_model, "fitting_body")
    out = model(BodyParams.from_numpy({k: v[None] for k, v in results.frames[0].body.items()}))
    f = seq.frame(0)
    drawn = mesh_silhouette(out.vertices[0].detach().numpy(), model.faces.numpy(), seq.intrinsics)
    uv = project(model.keypoints(out, "body25"), seq.intrinsics)[0].detach().numpy()
    seen = f.keypoints[:, 2] > 0.2
    err = np.linalg.norm(uv[seen] - f.keypoints[seen, :2], axis=1) / mask_height(f.person_mask)
    return {"silhouette": silhouette, "body_iou": mask_iou(drawn, f.person_mask),
            "keypoint_error_median": float(np.median(err))}
