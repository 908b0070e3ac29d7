"""`vistracker bench sifnet`: SIF-Net's raw predictions on a split, then HVOP-Net on them.

Per sequence: the SMPL-T prefit (batch, with SmoothNet, as the paper conditions SIF-Net),
then each SIF-Net variant frame by frame, then HVOP-Net and SLERP over its rotations. The
figures (supplementary table "Importance of SMPL-T conditioning", plus what a robot needs):
  - object Chamfer and v2v after centring prediction and ground truth at the origin, cm;
  - the object translation relative to the body root (predicted object − predicted body
    against the same in the ground truth), and absolute in the camera frame beside the
    body root's own absolute error, cm;
  - the symmetry-aware rotation error in bins of the true visibility, raw and after
    HVOP-Net / SLERP; the visibility's mean absolute error;
  - contact precision and recall over (frame, body part) pairs against the ground truth's;
  - the human side: how far the SMPL-T body's vertices lie from the true body surface, and
    how far the same vertices moved onto SIF-Net's human surface do (both shifted by the same
    offset, the SMPL-T body's centroid onto the truth's): what the joint optimisation's body
    stage (Eq. 3) could gain from SIF-Net's human field.
Results go to OUT/METHOD/SEQUENCE/results.json, with SIF-Net's points of each frame in
evidence.npz beside them for `bench pipeline` (resumable: a finished sequence is read back).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from vistracker_ros.results import FrameResult, Results, load_results, save_results

__all__ = ["VIS_BINS", "filled_rotations", "format_sifnet_table", "plot_sifnet", "real_sample_iou", "predict_sequence", "run_sifnet_benchmark"]

VIS_BINS = ((0.0, 0.3), (0.3, 0.5), (0.5, 1.01))
# SIF-Net's field covers ±1 m around the body centre: frames whose object is farther (people
# walking up to it) are reported apart too.
NEAR_M = 1.0
EVIDENCE_FILE = "evidence.npz"
# Moves of the SMPL-T vertices onto SIF-Net's human surface, for the human-side figures.
HUMAN_STEPS = 3


def sequence_outputs_saved(folder: Path) -> bool:
    """Whether ``sequence_outputs`` has kept all it writes in ``folder``."""
    return all((folder / f).exists() for f in ("results.json", "times.json", EVIDENCE_FILE))


def sequence_outputs(seq, prefit: Results, predictor, folder: Path, frames: int | None = None,
                     pitch_deg: float | None = None) -> tuple[Results, dict]:
    """``predict_sequence`` kept in ``folder``: results.json, times.json and the joint
    optimisation's evidence (EVIDENCE_FILE); read back when all three are there."""
    from vistracker_ros.joint_optimisation.evidence import FrameEvidence, save_evidence

    file, timing, evidence = folder / "results.json", folder / "times.json", folder / EVIDENCE_FILE
    if sequence_outputs_saved(folder):
        return load_results(file), json.loads(timing.read_text())
    outputs: list = []
    pred, t = predict_sequence(seq, prefit, predictor, frames, outputs, pitch_deg)
    save_results(pred, file)
    timing.write_text(json.dumps(t))
    parts = predictor.vertex_parts
    save_evidence(evidence, [None if o is None else FrameEvidence.of(o, parts, None, None, seq.intrinsics)
                             for o in outputs])
    return pred, t


def predict_sequence(seq, prefit: Results, predictor, frames: int | None = None,
                     outputs: list | None = None, pitch_deg: float | None = None) -> tuple[Results, dict]:
    """SIF-Net over a sequence's frames with the prefit's bodies: results with object poses,
    visibilities and contact parts; and the time spent per frame (seconds). ``outputs``, when
    given, receives each frame's SifNetOutput (None for a frame without body or masks). The
    floor is the one under the bodies up to each frame, as the node's (``pitch_deg``: the
    camera's, where known)."""
    from vistracker_ros.objects import load_template
    from vistracker_ros.sifnet.inputs import SifNetInputError

    symmetry = load_template(seq.object_template or seq.object_category).symmetry
    out = Results(body_model=prefit.body_model, object_category=seq.object_category,
                  object_template=seq.object_template, fps=seq.fps)
    bodies = {f.name: f for f in prefit.frames}
    times = {"prepare": [], "predict": []}
    floors = predictor.floor_tracker(pitch_deg)
    for i in range(len(seq) if frames is None else min(frames, len(seq))):
        f = seq.frame(i)
        body = bodies.get(f.name)
        result = FrameResult(name=f.name, stamp_ns=f.stamp_ns, valid=False)
        pred = None
        if body is not None and body.valid:
            result = FrameResult(name=f.name, stamp_ns=f.stamp_ns, body=body.body, object_visibility=0.0)
            t0 = time.perf_counter()
            floor, vertices = predictor.track_floor(floors, body.body)
            try:
                prepared = predictor.prepare(f.image, f.person_mask, f.object_mask, seq.intrinsics)
            except SifNetInputError:
                prepared = None
            t1 = time.perf_counter()
            if prepared is not None:
                pred = predictor.predict(prepared, body.body, symmetry, floor, vertices)
                times["prepare"].append(t1 - t0)
                times["predict"].append(time.perf_counter() - t1)
                result.object_visibility = pred.visibility
                if pred.rotation is not None:
                    result.object_rotation, result.object_translation = pred.rotation, pred.translation
                result.contacts = {"parts": pred.contact_parts()}
        out.frames.append(result)
        if outputs is not None:
            outputs.append(pred)
    return out, times


def filled_rotations(results: Results):
    """Rotations (T, 3, 3) with frames without a prediction filled from the previous one, and
    visibility (T,) 0 there; None when no frame has a prediction."""
    rots, vis, last = [], [], None
    for f in results.frames:
        if f.object_rotation is not None:
            last = f.object_rotation
        rots.append(last)
        vis.append((f.object_visibility or 0.0) if f.object_rotation is not None else 0.0)
    first = next((r for r in rots if r is not None), None)
    if first is None:
        return None, None
    return np.stack([first if r is None else r for r in rots]), np.asarray(vis)


def _sequence_metrics(pred: Results, gt: Results, template, infillers: dict) -> list[dict]:
    """One row per frame with a body: its errors, raw and after each infiller."""
    from vistracker_ros.evaluation.metrics import SurfaceSampler, chamfer_cm, v2v_cm
    from vistracker_ros.hvop.infill import ObjectTrack
    from vistracker_ros.hvop.sequences import body_rotations

    sampler = SurfaceSampler(template.faces, 2000)
    gt_by = {f.name: f for f in gt.frames}
    rows = []
    for i, f in enumerate(pred.frames):
        g = gt_by.get(f.name)
        if g is None or f.body is None:
            continue
        row = {"index": i, "vis_gt": float(g.object_visibility or 0.0), "vis": f.object_visibility,
               "parts": sorted((f.contacts or {}).get("parts", [])), "parts_gt": sorted((g.contacts or {}).get("parts", [])),
               "body_abs_cm": 100 * float(np.linalg.norm(f.body["transl"] - g.body["transl"])),
               "near": bool(np.linalg.norm(g.object_translation - g.body["transl"]) <= NEAR_M)}
        if f.object_rotation is not None:
            vp = template.posed(f.object_rotation, np.zeros(3))
            vg = template.posed(g.object_rotation, np.zeros(3))
            row.update(
                cd_cm=chamfer_cm(sampler.sample(vp, i), sampler.sample(vg, i)), v2v_cm=v2v_cm(vp, vg),
                rel_cm=100 * float(np.linalg.norm((f.object_translation - f.body["transl"])
                                                  - (g.object_translation - g.body["transl"]))),
                abs_cm=100 * float(np.linalg.norm(f.object_translation - g.object_translation)),
                rot_deg=float(template.symmetry.error_deg(g.object_rotation[None], f.object_rotation[None])[0]))
        rows.append(row)
    # HVOP-Net and SLERP over the predicted rotations, with the prefit's bodies and SIF-Net's visibility.
    rot, vis = filled_rotations(pred)
    if rot is not None:
        body = pred.stacked_body([pred.frames[r["index"]] for r in rows])
        body_rot = body_rotations(body).astype(np.float32)
        idx = [r["index"] for r in rows]
        track = ObjectTrack(body_rot, body["transl"], rot[idx], vis[idx], template.symmetry)
        gt_rot = np.stack([gt_by[pred.frames[i].name].object_rotation for i in idx])
        for name, method in infillers.items():
            err = template.symmetry.error_deg(gt_rot, method(track))
            for r, e in zip(rows, err):
                r[f"rot_{name}_deg"] = float(e)
    return rows


def _human_surface_rows(rows: list[dict], evidence, gt: Results, body_model, names: list[str]) -> None:
    """Adds to each row (frame) the mean distance, cm, from the SMPL-T vertices to the true body
    surface (human_smplt_cm) and from the same vertices moved onto SIF-Net's human surface
    (human_sifnet_cm), both shifted by the SMPL-T centroid's offset from the truth's (the field
    is conditioned on the SMPL-T body's position: only its change of shape is measured)."""
    import torch
    from scipy.spatial import cKDTree

    from vistracker_ros.body import BodyParams
    from vistracker_ros.evaluation.metrics import SurfaceSampler

    sampler = SurfaceSampler(body_model.faces.numpy(), 10_000)
    gt_by = {f.name: f for f in gt.frames}
    for r in rows:
        e = evidence[r["index"]]
        g = gt_by[names[r["index"]]]
        if e is None or e.body_surface is None or g.body is None:
            continue
        with torch.no_grad():
            true = body_model(BodyParams.from_numpy({k: np.asarray(v)[None] for k, v in g.body.items()})).vertices[0]
        true = true.numpy()
        tree = cKDTree(sampler.sample(true, r["index"]))
        shift = true.mean(0) - e.body_vertices.mean(0)
        r["human_smplt_cm"] = 100 * float(tree.query(e.body_vertices + shift)[0].mean())
        r["human_sifnet_cm"] = 100 * float(tree.query(e.body_surface + shift)[0].mean())


def _summary(rows: list[dict], infillers, near: bool = True) -> dict:
    def med(key, sel=lambda r: True):
        vals = [r[key] for r in rows if key in r and sel(r)]
        return (float(np.median(vals)) if vals else float("nan")), len(vals)

    s = {}
    for key in ("cd_cm", "v2v_cm", "rel_cm", "abs_cm", "body_abs_cm", "rot_deg", "human_smplt_cm", "human_sifnet_cm"):
        vals = [r[key] for r in rows if key in r]
        s[key + "_mean"] = float(np.mean(vals)) if vals else float("nan")
        s[key + "_median"] = float(np.median(vals)) if vals else float("nan")
    s["frames"] = len(rows)
    s["frames_with_pose"] = sum("rot_deg" in r for r in rows)
    for lo, hi in VIS_BINS:
        tag = f"vis_{lo:.1f}_{min(hi, 1.0):.1f}"
        inbin = lambda r, lo=lo, hi=hi: lo <= r["vis_gt"] < hi  # noqa: E731
        s[f"rot_deg_median_{tag}"], s[f"frames_{tag}"] = med("rot_deg", inbin)
        for name in infillers:
            s[f"rot_{name}_deg_median_{tag}"], _ = med(f"rot_{name}_deg", inbin)
            vals = [r[f"rot_{name}_deg"] for r in rows if f"rot_{name}_deg" in r and inbin(r)]
            s[f"rot_{name}_deg_mean_{tag}"] = float(np.mean(vals)) if vals else float("nan")
    vis = [abs(r["vis"] - r["vis_gt"]) for r in rows if r["vis"] is not None]
    s["visibility_mae"] = float(np.mean(vis)) if vis else float("nan")
    tp = sum(len(set(r["parts"]) & set(r["parts_gt"])) for r in rows)
    n_pred = sum(len(r["parts"]) for r in rows)
    n_gt = sum(len(r["parts_gt"]) for r in rows)
    s["contact_precision"] = tp / n_pred if n_pred else float("nan")
    s["contact_recall"] = tp / n_gt if n_gt else float("nan")
    if near:  # the same over the frames whose object lies within NEAR_M of the body centre
        s["object_within_1m"] = _summary([r for r in rows if r["near"]], infillers, near=False)
    return s


def run_sifnet_benchmark(split: Path, out: Path, weights: dict[str, Path], sequences: int | None = None,
                         frames: int | None = None, progress=print, known_floor: bool = False) -> dict:
    """Every method of ``weights`` (name → SIF-Net weights file) over the split's sequences.
    ``known_floor``: the prefit is told each sequence's camera height and pitch
    (``BehaveSequence.known_floor``); OUT keeps whichever prefit made it first."""
    import torch

    from vistracker_ros.body import create_body_model
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, SlerpInfill, load_hvop
    from vistracker_ros.joint_optimisation.evidence import load_evidence
    from vistracker_ros.objects import load_template
    from vistracker_ros.prefit.run import run_prefit
    from vistracker_ros.sifnet.model import load_sifnet
    from vistracker_ros.sifnet.predict import SifNetPredictor
    from vistracker_ros.smoothnet import load_smoothnet

    seqs = sorted(p.parent for p in Path(split).glob("*/gt.json"))[:sequences]
    if not seqs:
        raise FileNotFoundError(f"{split}: no sequence folders with gt.json")
    body_model = create_body_model("anny", "fitting")
    predictors = {name: SifNetPredictor(load_sifnet(path), body_model, human_steps=HUMAN_STEPS)
                  for name, path in weights.items()}
    infillers = {"hvop": HVOPInfill(load_hvop(HVOP_PATH), load_smoothnet()), "slerp": SlerpInfill()}
    rows: dict[str, list] = {name: [] for name in weights}
    times: dict[str, dict[str, list]] = {name: {"prepare": [], "predict": []} for name in weights}
    t_start = time.perf_counter()
    for n, seq_dir in enumerate(seqs, 1):
        seq = BehaveSequence(seq_dir)
        gt = seq.ground_truth()
        prefit_file = out / "prefit" / seq_dir.name / "results.json"
        if prefit_file.exists():
            prefit = load_results(prefit_file)
        else:
            prefit, _ = run_prefit(seq, "smplt+smooth", frames, **(seq.known_floor() if known_floor else {}))
            save_results(prefit, prefit_file)
        template = load_template(seq.object_template or seq.object_category)
        for name, predictor in predictors.items():
            pred, t = sequence_outputs(seq, prefit, predictor, out / name / seq_dir.name, frames,
                                       seq.camera_pitch if known_floor else None)
            for key in times[name]:
                times[name][key] += t[key]
            seq_rows = _sequence_metrics(pred, gt, template, infillers)
            _human_surface_rows(seq_rows, load_evidence(out / name / seq_dir.name / EVIDENCE_FILE, seq.intrinsics),
                                gt, body_model, [f.name for f in pred.frames])
            for r in seq_rows:
                r["sequence"] = seq_dir.name
            rows[name] += seq_rows
            s = _summary(seq_rows, infillers)
            progress(f"[{n}/{len(seqs)}] {name} {seq_dir.name}: CD {s['cd_cm_mean']:.2f} cm, rel. transl. "
                     f"{s['rel_cm_mean']:.1f} cm, rotation median {s['rot_deg_median']:.1f}°, visibility MAE "
                     f"{s['visibility_mae']:.3f} ({time.perf_counter() - t_start:.0f} s elapsed)")
    report = {"split": str(split), "sequences": [s.name for s in seqs], "threads": torch.get_num_threads(),
              "known_floor": known_floor, "methods": {}}
    for name in weights:
        summary = _summary(rows[name], infillers)
        for key, vals in times[name].items():
            summary[f"{key}_ms_median"] = 1000 * float(np.median(vals)) if vals else float("nan")
        summary["stage_ms_median"] = 1000 * float(np.median(np.add(times[name]["prepare"], times[name]["predict"])))
        report["methods"][name] = summary
    return report


def format_sifnet_table(report: dict) -> str:
    lines = ["| method | CD (cm) | v2v (cm) | transl. rel. body (cm) | transl. abs (cm) | body root abs (cm) | "
             "rot. median vis ≥ 0.5 | vis. MAE | contact P / R | ms / frame |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, whole in report["methods"].items():
        for label, s in ((name, whole), (f"{name}, object within 1 m", whole["object_within_1m"])):
            lines.append(f"| {label} | {s['cd_cm_mean']:.2f} | {s['v2v_cm_mean']:.2f} | {s['rel_cm_mean']:.2f} | "
                         f"{s['abs_cm_mean']:.2f} | {s['body_abs_cm_mean']:.2f} | {s['rot_deg_median_vis_0.5_1.0']:.1f}° | "
                         f"{s['visibility_mae']:.3f} | {s['contact_precision']:.2f} / {s['contact_recall']:.2f} | "
                         f"{whole['stage_ms_median']:.0f} |")
    lines += ["", "| method | vis < 0.3: raw | HVOP-Net | SLERP | 0.3–0.5: raw | HVOP-Net | SLERP | ≥ 0.5: raw | frames < 0.3 |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, s in report["methods"].items():
        cells = []
        for tag in ("vis_0.0_0.3", "vis_0.3_0.5"):
            cells += [f"{s[f'rot_deg_median_{tag}']:.1f}°", f"{s[f'rot_hvop_deg_median_{tag}']:.1f}°",
                      f"{s[f'rot_slerp_deg_median_{tag}']:.1f}°"]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {s['rot_deg_median_vis_0.5_1.0']:.1f}° | "
                     f"{s['frames_vis_0.0_0.3']} |")
    lines += ["", "| method | body vertices to the true surface, cm: SMPL-T | moved onto SIF-Net's human surface |",
              "|---|---|---|"]
    for name, s in report["methods"].items():
        lines.append(f"| {name} | {s['human_smplt_cm_mean']:.2f} | {s['human_sifnet_cm_mean']:.2f} |")
    return "\n".join(lines)


def plot_sifnet(report: dict, path: Path) -> Path:
    """Median rotation error per visibility bin: each method raw, after HVOP-Net and after SLERP."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tags = [f"vis_{lo:.1f}_{min(hi, 1.0):.1f}" for lo, hi in VIS_BINS]
    labels = [f"[{lo:.1f}, {min(hi, 1.0):.1f})" for lo, hi in VIS_BINS]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = np.arange(len(tags))
    for name, s in report["methods"].items():
        for kind, style in (("", "-o"), ("hvop_", "--s"), ("slerp_", ":^")):
            ax.plot(x, [s[f"rot_{kind}deg_median_{t}"] for t in tags], style, label=f"{name} {kind.rstrip('_') or 'raw'}")
    ax.set_xticks(x, labels)
    ax.set_xlabel("true visibility")
    ax.set_ylabel("rotation error, median (°)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def real_sample_iou(folder: Path, category: str, weights: Path, work: Path) -> dict:
    """SIF-Net on one real photograph in the CHORE sample layout (FOLDER/k1.color.jpg,
    k1.person_mask.jpg, k1.obj_mask.jpg, k1.color.json; no intrinsics: the Kinect k1's scaled
    to the image, as for real BEHAVE data): the prefit on its keypoints, SIF-Net, and the IoU of
    the projected predicted object with the given object mask (``iou``), and the same after the
    joint optimisation's object stage on that frame (``iou_joint``: the mask's start and its
    silhouette, SIF-Net's points and contacts; one frame, so no temporal term)."""
    from vistracker_ros.body import create_body_model
    from vistracker_ros.data.behave import single_frame_sequence
    from vistracker_ros.evaluation import mask_iou
    from vistracker_ros.joint_optimisation.evidence import FrameEvidence
    from vistracker_ros.joint_optimisation.object_stage import fit_object
    from vistracker_ros.joint_optimisation.run import start_translation
    from vistracker_ros.objects import load_template
    from vistracker_ros.prefit.run import run_prefit
    from vistracker_ros.sifnet.model import load_sifnet
    from vistracker_ros.sifnet.predict import SifNetPredictor

    seq = single_frame_sequence(folder, work, category)
    prefit, _ = run_prefit(seq, "smplt")
    f = seq.frame(0)
    predictor = SifNetPredictor(load_sifnet(weights), create_body_model("anny", "fitting"))
    template = load_template(category)
    pred = predictor.predict(predictor.prepare(f.image, f.person_mask, f.object_mask, seq.intrinsics),
                             prefit.frames[0].body, template.symmetry)
    out = {"sample": str(folder), "category": category, "visibility": pred.visibility}
    if pred.rotation is None:
        return out | {"iou": 0.0}
    drawn = template.silhouette(pred.rotation, pred.translation, seq.intrinsics)
    evidence = FrameEvidence.of(pred, predictor.vertex_parts, f.object_mask, f.person_mask, seq.intrinsics)
    start = start_translation(template, pred.rotation, pred.translation, evidence)
    fit = fit_object(template, [evidence], pred.rotation[None], start[None])
    joint = template.silhouette(fit.rotation[0], fit.translation[0], seq.intrinsics)
    return out | {"iou": mask_iou(drawn, f.object_mask), "iou_joint": mask_iou(joint, f.object_mask),
                  "mask_pixels": int(f.object_mask.sum()), "projected_pixels": int(drawn.sum()),
                  "depth_m": float(pred.translation[2]), "depth_joint_m": float(fit.translation[0][2])}
