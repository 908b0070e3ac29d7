"""`vistracker bench pipeline`: the whole method over a split, scored by the paper's protocol.

The stages before the joint optimisation are `bench sifnet`'s (the prefit, batch with
SmoothNet; SIF-Net per frame with its points), in the same folder layout and reused from it.
Then, per sequence and method, the final results go to OUT/pipeline/METHOD/SEQUENCE/results.json
(resumable) and are scored (SMPL and object Chamfer at w=1 and w=10, the object's rotation and
translation in the camera frame). Methods:
  no_joint    SIF-Net's translation and HVOP-Net's rotation, the prefit's body (the ablation
              "without the joint optimisation")
  no_hvop     the object stage from SIF-Net's own rotations (no HVOP-Net)
  no_smplt    full_batch from the SIF-Net trained without SMPL-T conditioning (`bench sifnet`'s
              no_smplt outputs)
  chore_like  CHORE's recipe: the fixed-depth prefit per frame, SIF-Net without SMPL-T conditioned
              on it, the object fitted frame by frame (field, silhouette, contacts; no temporal
              term, no HVOP-Net)
  phosa_like  PHOSA's recipe (joint_optimisation.phosa_like): no network for the object; each
              frame's body placed alone by its keypoints, the object fitted to its mask from
              random starts, then the body scaled about the camera to meet it with a hand over it
  full_batch  the object stage over windows of 96 frames after HVOP-Net, the body rescaled
  full_online the same frame by frame as on a live camera (joint_optimisation.ObjectStageStream);
              the prefit's bodies are the batch ones still
  graph       the whole graph as `vistracker run --source behave:SEQUENCE` runs it, online from the
              first stage to the last (windowed prefit, SIF-Net, HVOP-Net's sliding infill, the joint
              node), in one process: its results and its throughput and latency
"""
from __future__ import annotations

import functools
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vistracker_ros.joint_optimisation.body_stage import BodyStageConfig
from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig
from vistracker_ros.results import load_results, save_results

__all__ = ["PIPELINE_METHODS", "KEYS", "format_pipeline_table", "run_pipeline_benchmark"]

PIPELINE_METHODS = ("no_joint", "no_hvop", "no_smplt", "full_batch", "full_online", "graph", "chore_like",
                    "phosa_like")
# Where each method's SIF-Net outputs come from (OUT/SOURCE/SEQUENCE).
_SIFNET_SOURCE = {"no_smplt": "no_smplt", "chore_like": "chore_sifnet"}
# CHORE-like: each frame alone, no HVOP-Net to stay near, no floor.
CHORE_CONFIG = {"w_accel": 0.0, "w_rotation": 0.0, "w_floor": 0.0, "w_upright": 0.0}
# The batch methods with the joint optimisation start it with the body stage (Eq. 3); the
# online ones do not have it yet.
BODY_STAGE_METHODS = ("no_hvop", "no_smplt", "full_batch")
CHAMFER_KEYS = ("smpl_cd_w1", "smpl_cd_w10", "obj_cd_w1", "obj_cd_w10")
KEYS = (*CHAMFER_KEYS, "obj_rot_sym_deg", "obj_transl_cm", "body_root_cm")


def _method_results(method: str, seq, prefit, raw, evidence, infill, cfg: ObjectStageConfig, model,
                    body: BodyStageConfig | None = None, pitch_deg: float | None = None):
    from vistracker_ros.joint_optimisation.body_stage import fit_body_results
    from vistracker_ros.joint_optimisation.run import fit_object_online, fit_object_windows, joint_results, object_init
    from vistracker_ros.objects import load_template

    if body is not None and method in BODY_STAGE_METHODS:
        prefit = fit_body_results(prefit, seq.keypoints(), seq.intrinsics, evidence, body)

    template = load_template(seq.object_template or seq.object_category)
    # no_joint keeps SIF-Net's translation: the ablation without the joint optimisation.
    init = object_init(raw, prefit, None if method in ("no_hvop", "chore_like") else infill, template,
                       evidence if method != "no_joint" else None)
    if init is None:   # no frame with an object pose: the body alone
        return joint_results(prefit, raw, None, None, None, None)
    # Fitted from the first frame SIF-Net gave a pose on, as the graph does.
    first, tracked, evidence = init.first, init.tracked(), evidence[init.first:]
    if method == "no_joint":
        return joint_results(prefit, raw, tracked.rotation, tracked.translation, None, None, first)
    if method == "chore_like":
        rot, transl, scale = fit_object_windows(template, evidence, tracked, replace(cfg, **CHORE_CONFIG), window=1)
        return joint_results(prefit, raw, rot, transl, scale, None, first)
    fit = fit_object_online if method == "full_online" else fit_object_windows
    rot, transl, scale = fit(template, evidence, tracked, cfg, pitch_deg=pitch_deg)
    return joint_results(prefit, raw, rot, transl, scale, model if cfg.fit_scale else None, first)


def _stage_inputs(seq, out: Path, source: str, frames: int | None, progress, chore_predictor):
    """(prefit, SIF-Net's results, the evidence with the masks) of a sequence for a method whose
    SIF-Net outputs are in OUT/SOURCE; CHORE-like's (the fixed-depth prefit, SIF-Net without
    SMPL-T conditioned on it: ``chore_predictor()``) are made here the first time."""
    from vistracker_ros.joint_optimisation.evidence import load_evidence
    from vistracker_ros.joint_optimisation.run import empty_evidence
    from vistracker_ros.sifnet.benchmark import EVIDENCE_FILE

    name = seq.root.name
    prefit_file = out / "prefit" / name / "results.json"
    if source == "chore_sifnet":
        from vistracker_ros.sifnet.benchmark import sequence_outputs, sequence_outputs_saved

        prefit_file = _prefit_file(seq, out, "fixed-depth", frames, progress)
        if not sequence_outputs_saved(out / source / name):   # its predictor only when needed
            sequence_outputs(seq, load_results(prefit_file), chore_predictor(), out / source / name, frames)

    def masks(i):
        f = seq.frame(i)
        return f.object_mask, f.person_mask

    evidence = [e if e is not None else empty_evidence(seq.intrinsics)
                for e in load_evidence(out / source / name / EVIDENCE_FILE, seq.intrinsics, masks)]
    return load_results(prefit_file), load_results(out / source / name / "results.json"), evidence


def _prefit_file(seq, out: Path, method: str, frames: int | None, progress) -> Path:
    """OUT/prefit_METHOD/SEQUENCE/results.json of a per-frame prefit baseline, made the first time."""
    from vistracker_ros.prefit.run import run_prefit

    path = out / f"prefit_{method.replace('-', '_')}" / seq.root.name / "results.json"
    if not path.exists():
        progress(f"{seq.root.name}: the {method} prefit")
        save_results(run_prefit(seq, method, frames)[0], path)
    return path


def _phosa_like_results(seq, out: Path, frames: int | None, model, progress):
    """PHOSA-like's results for a sequence: the per-frame bodies and the objects fitted to them."""
    import torch

    from vistracker_ros.body import BodyParams
    from vistracker_ros.joint_optimisation.phosa_like import fit_phosa_like
    from vistracker_ros.body import scale_body
    from vistracker_ros.objects import load_template
    from vistracker_ros.results import FrameResult, Results

    prefit = load_results(_prefit_file(seq, out, "per-frame", frames, progress))
    bodies = prefit.stacked_body()
    with torch.no_grad():
        vertices = model(BodyParams.from_numpy(bodies)).vertices.numpy()
    masks = [(f.object_mask, f.person_mask) for f in (seq.frame(i) for i in range(len(prefit.frames)))]
    template = load_template(seq.object_template or seq.object_category)
    rot, transl, scale, _ = fit_phosa_like(template, masks, seq.intrinsics, vertices, model.vertex_parts.numpy(),
                                           progress=progress)
    # The bodies scaled by their frames' s, frames of one s (to 2 %) at once: the per-frame
    # start shares one shape over the sequence, and a rescaled shape costs a fit (scale_body).
    rounded = np.round(scale / 0.02) * 0.02
    for k in np.unique(rounded):
        sel = np.flatnonzero(rounded == k)
        scaled = scale_body(model, {key: v[sel] for key, v in bodies.items()}, float(k), iterations=20)
        for key in bodies:
            bodies[key][sel] = scaled[key]
    out_results = Results(body_model=prefit.body_model, object_category=seq.object_category,
                          object_template=seq.object_template, fps=prefit.fps)
    for i, f in enumerate(prefit.frames):
        posed = np.isfinite(transl[i]).all()
        out_results.frames.append(FrameResult(name=f.name, stamp_ns=f.stamp_ns, valid=f.valid,
                                              body={key: bodies[key][i] for key in bodies},
                                              object_rotation=rot[i] if posed else None,
                                              object_translation=transl[i] if posed else None))
    return out_results


def _graph_results(seq_dir: Path, folder: Path, frames: int | None):
    """The graph over one sequence: its results and {fps, output_fps, latency_p50_ms, latency_p90_ms, seconds}."""
    from vistracker_ros.nodes.graph import run_graph

    summary = run_graph(f"behave:{seq_dir}", out=folder / "results.json", frames=frames, log=lambda *_: None)
    lat = summary.latency_ms
    return load_results(folder / "results.json"), {
        "fps": summary.fps, "output_fps": summary.output_fps, "latency_p50_ms": lat.get("p50", float("nan")),
        "latency_p90_ms": lat.get("p90", float("nan")),
        "seconds": summary.seconds, "image": list(summary.image_size or ())}


def _body_root_cm(pred, gt) -> float:
    gb = {f.name: f for f in gt.frames}
    err = [np.linalg.norm(f.body["transl"] - gb[f.name].body["transl"]) for f in pred.frames
           if f.valid and f.body is not None and f.name in gb and gb[f.name].body is not None]
    return 100 * float(np.mean(err)) if err else float("nan")


def run_pipeline_benchmark(split: Path, out: Path, methods=PIPELINE_METHODS, sequences: int | None = None,
                           frames: int | None = None, cfg: ObjectStageConfig = ObjectStageConfig(),
                           weights: Path | None = None, progress=print,
                           body: BodyStageConfig | None = BodyStageConfig(), known_floor: bool = False) -> dict:
    import torch

    from vistracker_ros.body import create_body_model
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.evaluation import evaluate
    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, load_hvop
    from vistracker_ros.sifnet import SifNetPredictor, load_sifnet
    from vistracker_ros.sifnet.benchmark import run_sifnet_benchmark
    from vistracker_ros.sifnet.model import SIFNET_ABLATION_PATH, SIFNET_PATH
    from vistracker_ros.smoothnet import load_smoothnet

    models = {"sifnet": weights or SIFNET_PATH}
    if {"no_smplt", "chore_like"} & set(methods):
        models["no_smplt"] = SIFNET_ABLATION_PATH
    run_sifnet_benchmark(split, out, models, sequences, frames, progress, known_floor)
    seqs = sorted(p.parent for p in Path(split).glob("*/gt.json"))[:sequences]
    infill = HVOPInfill(load_hvop(HVOP_PATH), load_smoothnet())
    model = create_body_model("anny", "fitting")
    # SIF-Net without SMPL-T for the CHORE-like inputs: made once, when a sequence first needs it.
    chore_predictor = functools.cache(lambda: SifNetPredictor(load_sifnet(SIFNET_ABLATION_PATH), model))
    per_seq: dict[str, dict[str, dict]] = {m: {} for m in methods}
    t_start = time.perf_counter()
    for n, seq_dir in enumerate(seqs, 1):
        seq = BehaveSequence(seq_dir)
        gt = seq.ground_truth()
        inputs: dict[str, tuple] = {}   # SIF-Net source → (prefit, raw, evidence)
        for method in methods:
            folder = out / "pipeline" / method / seq_dir.name
            metrics_file = folder / "metrics.json"
            if metrics_file.exists():
                per_seq[method][seq_dir.name] = json.loads(metrics_file.read_text())
                continue
            source = _SIFNET_SOURCE.get(method, "sifnet")
            if source not in inputs and method not in ("graph", "phosa_like"):
                inputs[source] = _stage_inputs(seq, out, source, frames, progress, chore_predictor)
            t0 = time.perf_counter()
            if method == "graph":
                results, run = _graph_results(seq_dir, folder, frames)
            elif method == "phosa_like":
                results = _phosa_like_results(seq, out, frames, model, progress)
                run = {"seconds": time.perf_counter() - t0}
                save_results(results, folder / "results.json")
            else:
                results = _method_results(method, seq, *inputs[source], infill, cfg, model, body,
                                          seq.camera_pitch if known_floor else None)
                run = {"seconds": time.perf_counter() - t0}
                save_results(results, folder / "results.json")
            seconds = run["seconds"]
            metrics = {k: v for k, v in evaluate(results, gt).metrics.items() if isinstance(v, (int, float))}
            metrics.update(body_root_cm=_body_root_cm(results, gt), frames=len(results.frames), **run)
            metrics_file.write_text(json.dumps(metrics, indent=1))
            per_seq[method][seq_dir.name] = metrics
            progress(f"[{n}/{len(seqs)}] {method} {seq_dir.name}: SMPL {metrics['smpl_cd_w10']:.2f}, object "
                     f"{metrics.get('obj_cd_w10', float('nan')):.2f} cm at w=10 ({seconds:.0f} s; "
                     f"{time.perf_counter() - t_start:.0f} s elapsed)")
    summary = {}
    for method, rows in per_seq.items():
        weight = np.array([r["frames"] for r in rows.values()], float)
        summary[method] = {k: float(np.nansum([r.get(k, np.nan) * w for r, w in zip(rows.values(), weight)]) / weight.sum())
                           for k in KEYS}
        summary[method]["ms_per_frame"] = 1000 * sum(r["seconds"] for r in rows.values()) / weight.sum()
        # Scored frames the method gave no object pose (the object's figures leave them out).
        summary[method]["frames_without_object"] = int(sum(r.get("frames_without_object", 0) for r in rows.values()))
        if method == "graph":
            # (output_fps: not in the rows of runs before it was measured)
            summary[method].update({k: float(np.nanmean([r.get(k, np.nan) for r in rows.values()]))
                                    for k in ("fps", "output_fps", "latency_p50_ms", "latency_p90_ms")})
    return {"split": str(split), "sequences": [s.name for s in seqs], "threads": torch.get_num_threads(),
            "config": cfg.to_dict(), "body_stage": None if body is None else body.to_dict(), "methods": summary,
            "per_sequence": per_seq}


def metric_noise(split: Path, out: Path, sequences: list[str]) -> dict:
    """The protocol's own sampling noise: each ground truth scored against itself with samples
    drawn independently (``evaluate(..., prediction_seed=1)``), means over the frames; kept
    per sequence in OUT/pipeline/metric_noise/SEQUENCE.json."""
    from vistracker_ros.evaluation import evaluate

    rows = []
    for name in sequences:
        file = out / "pipeline" / "metric_noise" / f"{name}.json"
        if not file.exists():
            gt = load_results(Path(split) / name / "gt.json")
            m = evaluate(gt, gt, prediction_seed=1).metrics
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_text(json.dumps({k: m[k] for k in CHAMFER_KEYS} | {"frames": m["frames"]}))
        rows.append(json.loads(file.read_text()))
    weight = np.array([r["frames"] for r in rows], float)
    return {k: float(sum(r[k] * w for r, w in zip(rows, weight)) / weight.sum()) for k in CHAMFER_KEYS}


def occlusion_errors(split: Path, out: Path, methods, sequences: list[str]) -> dict:
    """Each method's mean object rotation (symmetry-aware, °) and translation (cm, camera frame)
    error per bin of the true visibility (``hvop.benchmark.BIN_EDGES``), over the frames of
    ``sequences`` that have both poses: the paper's error-vs-occlusion figure."""
    from vistracker_ros.hvop.benchmark import BIN_EDGES
    from vistracker_ros.objects import load_template

    edges = np.asarray(BIN_EDGES)

    def bin_of(vis: list[float]) -> np.ndarray:
        return np.clip(np.digitize(np.asarray(vis), edges[1:-1]), 0, len(edges) - 2)

    truth_vis: list[float] = []   # every true frame with a pose and a visibility
    rows = {m: ([], [], []) for m in methods}   # method → (visibility, rotation, translation) of its frames
    for name in sequences:
        gt = load_results(Path(split) / name / "gt.json")
        template = load_template(gt.object_spec)
        frames = [g for g in gt.frames if g.object_rotation is not None and g.object_visibility is not None]
        truth_vis += [g.object_visibility for g in frames]
        for method in methods:
            pred = {f.name: f for f in load_results(out / "pipeline" / method / name / "results.json").frames}
            vis, rot, transl = rows[method]
            for g in frames:
                p = pred.get(g.name)
                if p is None or p.object_rotation is None or not np.isfinite(p.object_rotation).all():
                    continue
                vis.append(g.object_visibility)
                rot.append(float(template.symmetry.error_deg(g.object_rotation[None], p.object_rotation[None])[0]))
                transl.append(100 * float(np.linalg.norm(p.object_translation - g.object_translation)))
    report = {"bin_edges": edges.tolist(), "bin_frames": np.bincount(bin_of(truth_vis), minlength=len(edges) - 1).tolist(),
              "methods": {}}
    for method, (vis, rot, transl) in rows.items():
        bins = bin_of(vis)
        report["methods"][method] = {
            key: [float(np.asarray(err)[bins == b].mean()) if (bins == b).any() else None for b in range(len(edges) - 1)]
            for key, err in (("rot_deg_bins", rot), ("transl_cm_bins", transl))}
    return report


def plot_occlusion(report: dict, path: Path) -> Path:
    """Rotation and translation error against occlusion, one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(report["bin_edges"])
    occlusion = 1.0 - 0.5 * (edges[1:] + edges[:-1])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=120)
    for ax, key, label in zip(axes, ("rot_deg_bins", "transl_cm_bins"), ("rotation error (°)", "translation error (cm)")):
        for method, v in report["methods"].items():
            ax.plot(occlusion, [np.nan if e is None else e for e in v[key]], marker="o", label=method)
        ax.set_xlabel("occlusion (1 − true visibility)")
        ax.set_ylabel(f"object {label}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


_LABELS = {"graph": "full pipeline, online (the graph)", "full_online": "full, online object stage",
           "full_batch": "full, batch", "chore_like": "CHORE-like", "phosa_like": "PHOSA-like",
           "no_smplt": "without SMPL-T",
           "no_hvop": "without HVOP-Net", "no_joint": "without the joint optimisation"}


def format_pipeline_table(report: dict) -> str:
    """The paper's Table 1 layout, its ablation table (w=10), then every figure of every method."""
    m = report["methods"]
    lines = ["Table 1 layout (Chamfer, cm):", "", "| method | SMPL w=1 | Obj. w=1 | SMPL w=10 | Obj. w=10 |",
             "|---|---|---|---|---|"]
    for key in ("graph", "full_online", "full_batch", "chore_like", "phosa_like"):
        if key in m:
            r = m[key]
            lines.append(f"| {_LABELS[key]} | {r['smpl_cd_w1']:.2f} | {r['obj_cd_w1']:.2f} | {r['smpl_cd_w10']:.2f} | "
                         f"{r['obj_cd_w10']:.2f} |")
    lines += ["", "Ablation (w=10, cm):", "", "| | SMPL | Obj. |", "|---|---|---|"]
    for key in ("no_smplt", "no_hvop", "no_joint", "full_batch", "graph"):
        if key in m:
            lines.append(f"| {_LABELS[key]} | {m[key]['smpl_cd_w10']:.2f} | {m[key]['obj_cd_w10']:.2f} |")
    lines += ["", "Every figure (rotation symmetry-aware; translation and body root in the camera frame; ms per "
              "frame of the method's own stages, the graph's from its first frame to its last output; the frames scored "
              "without an object pose, which the object's figures leave out):", "",
              "| method | SMPL w=1 | SMPL w=10 | object w=1 | object w=10 | rot. (sym.) ° | transl. cm | body root cm "
              "| ms/frame | frames without object |", "|" + "---|" * 10]
    for method, r in m.items():
        lines.append(f"| {method} | " + " | ".join(f"{r[k]:.2f}" for k in KEYS) + f" | {r['ms_per_frame']:.0f} | "
                     f"{r.get('frames_without_object', 0)} |")
    if "graph" in m:
        g = m["graph"]
        lines.append(f"\nThe graph (`vistracker run`, one process, {report['threads']} threads): {g['fps']:.2f} frames/s "
                     f"from the first frame in to the last out ({g['output_fps']:.2f} from the first out to the "
                     f"last), latency p50 {g['latency_p50_ms'] / 1000:.2f} s, p90 {g['latency_p90_ms'] / 1000:.2f} s "
                     "(means over the sequences).")
    if "metric_noise" in report:
        n = report["metric_noise"]
        lines.append(f"\nThe metric's own noise (each ground truth against itself, samples drawn apart): SMPL "
                     f"{n['smpl_cd_w1']:.2f} / {n['smpl_cd_w10']:.2f}, object {n['obj_cd_w1']:.2f} / "
                     f"{n['obj_cd_w10']:.2f} cm at w=1 / w=10.")
    return "\n".join(lines)


def config_with(overrides: list[str]) -> ObjectStageConfig:
    """ObjectStageConfig with KEY=VALUE overrides (``--set``), each value of its field's type."""
    cfg = ObjectStageConfig()
    fields = cfg.to_dict()
    changes = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY one of {', '.join(fields)}")
        kind = type(fields[key])
        changes[key] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(value)
    return replace(cfg, **changes)
