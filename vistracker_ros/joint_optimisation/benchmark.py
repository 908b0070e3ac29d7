"""`vistracker bench pipeline`: the whole method over a split, scored by the paper's protocol.

The stages before the joint optimisation are `bench sifnet`'s (the prefit, batch with
SmoothNet; SIF-Net per frame with its points), in the same folder layout and reused from it.
Then, per sequence and method, the final results go to OUT/pipeline/METHOD/SEQUENCE/results.json
(resumable) and are scored (SMPL and object Chamfer at w=1 and w=10, the object's rotation and
translation in the camera frame). Methods:
  no_joint    SIF-Net's translation and HVOP-Net's rotation, the prefit's body (the ablation
              "without the joint optimisation")
  no_hvop     the object stage from SIF-Net's own rotations (no HVOP-Net)
  full_batch  the object stage over windows of 96 frames after HVOP-Net, the body rescaled
  full_online the same frame by frame as on a live camera (joint_optimisation.ObjectStageStream);
              the prefit's bodies are the batch ones still
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from vistracker_ros.joint_optimisation.object_stage import ObjectStageConfig
from vistracker_ros.results import load_results, save_results

__all__ = ["PIPELINE_METHODS", "KEYS", "format_pipeline_table", "run_pipeline_benchmark"]

PIPELINE_METHODS = ("no_joint", "no_hvop", "full_batch", "full_online")
KEYS = ("smpl_cd_w1", "smpl_cd_w10", "obj_cd_w1", "obj_cd_w10", "obj_rot_sym_deg", "obj_transl_cm", "body_root_cm")


def _method_results(method: str, seq, prefit, raw, evidence, infill, cfg: ObjectStageConfig, model):
    from vistracker_ros.joint_optimisation.run import fit_object_online, fit_object_windows, joint_results, object_init
    from vistracker_ros.objects import load_template

    template = load_template(seq.object_template or seq.object_category)
    # no_joint keeps SIF-Net's translation: the ablation without the joint optimisation.
    init = object_init(raw, prefit, None if method == "no_hvop" else infill,
                       *((template, evidence) if method != "no_joint" else ()))
    if init is None:   # no frame with an object pose: the body alone
        return joint_results(prefit, raw, np.full((len(raw.frames), 3, 3), np.nan), np.full((len(raw.frames), 3), np.nan),
                             np.ones(len(raw.frames)), None)
    if method == "no_joint":
        return joint_results(prefit, raw, init.rotation, init.translation, np.ones(len(raw.frames)), None)
    fit = fit_object_online if method == "full_online" else fit_object_windows
    rot, transl, scale = fit(template, evidence, init, cfg)
    return joint_results(prefit, raw, rot, transl, scale, model if cfg.fit_scale else None)


def _body_root_cm(pred, gt) -> float:
    gb = {f.name: f for f in gt.frames}
    err = [np.linalg.norm(f.body["transl"] - gb[f.name].body["transl"]) for f in pred.frames
           if f.valid and f.body is not None and f.name in gb and gb[f.name].body is not None]
    return 100 * float(np.mean(err)) if err else float("nan")


def run_pipeline_benchmark(split: Path, out: Path, methods=PIPELINE_METHODS, sequences: int | None = None,
                           frames: int | None = None, cfg: ObjectStageConfig = ObjectStageConfig(),
                           weights: Path | None = None, progress=print) -> dict:
    import torch

    from vistracker_ros.body import create_body_model
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.evaluation import evaluate
    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, load_hvop
    from vistracker_ros.joint_optimisation.evidence import load_evidence
    from vistracker_ros.joint_optimisation.run import empty_evidence
    from vistracker_ros.sifnet.benchmark import EVIDENCE_FILE, run_sifnet_benchmark
    from vistracker_ros.sifnet.model import SIFNET_PATH
    from vistracker_ros.smoothnet import load_smoothnet

    run_sifnet_benchmark(split, out, {"sifnet": weights or SIFNET_PATH}, sequences, frames, progress)
    seqs = sorted(p.parent for p in Path(split).glob("*/gt.json"))[:sequences]
    infill = HVOPInfill(load_hvop(HVOP_PATH), load_smoothnet())
    model = create_body_model("anny", "fitting")
    per_seq: dict[str, dict[str, dict]] = {m: {} for m in methods}
    t_start = time.perf_counter()
    for n, seq_dir in enumerate(seqs, 1):
        seq = BehaveSequence(seq_dir)
        gt = seq.ground_truth()
        prefit = load_results(out / "prefit" / seq_dir.name / "results.json")
        raw = load_results(out / "sifnet" / seq_dir.name / "results.json")
        evidence = None
        for method in methods:
            folder = out / "pipeline" / method / seq_dir.name
            metrics_file = folder / "metrics.json"
            if metrics_file.exists():
                per_seq[method][seq_dir.name] = json.loads(metrics_file.read_text())
                continue
            if evidence is None and method != "no_joint":
                def masks(i, seq=seq):
                    f = seq.frame(i)
                    return f.object_mask, f.person_mask
                evidence = [e if e is not None else empty_evidence(seq.intrinsics) for e in
                            load_evidence(out / "sifnet" / seq_dir.name / EVIDENCE_FILE, seq.intrinsics, masks)]
            t0 = time.perf_counter()
            results = _method_results(method, seq, prefit, raw, evidence, infill, cfg, model)
            seconds = time.perf_counter() - t0
            save_results(results, folder / "results.json")
            metrics = {k: v for k, v in evaluate(results, gt).metrics.items() if isinstance(v, (int, float))}
            metrics.update(body_root_cm=_body_root_cm(results, gt), seconds=seconds, frames=len(results.frames))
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
    return {"split": str(split), "sequences": [s.name for s in seqs], "threads": torch.get_num_threads(),
            "config": cfg.to_dict(), "methods": summary, "per_sequence": per_seq}


def format_pipeline_table(report: dict) -> str:
    head = "| method | SMPL w=1 | SMPL w=10 | object w=1 | object w=10 | rot. (sym.) ° | transl. cm | body root cm | ms/frame |"
    lines = [head, "|" + "---|" * 9]
    for method, s in report["methods"].items():
        lines.append(f"| {method} | " + " | ".join(f"{s[k]:.2f}" for k in KEYS) + f" | {s['ms_per_frame']:.0f} |")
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
