"""`vistracker bench hvop`: object rotation error against visibility for HVOP-Net and its baselines.

Inputs are a split's ground-truth sequences whose object rotations are corrupted like a
per-frame predictor's (``corruption``), each sequence from its own seed. Errors are
symmetry-aware geodesic angles (a ball has no rotation error; a box none for its half
turns), per frame, binned by the ground-truth visibility.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from vistracker_ros.hvop.corruption import corrupt_rotations
from vistracker_ros.hvop.infill import Infiller, ObjectTrack
from vistracker_ros.hvop.sequences import PoseSequence
from vistracker_ros.objects import load_template

__all__ = ["BIN_EDGES", "corrupted_tracks", "run_benchmark", "occluded_error", "format_table", "plot_errors"]

BIN_EDGES = np.round(np.linspace(0.0, 1.0, 11), 2)


def corrupted_tracks(seqs: list[PoseSequence], seed: int = 0) -> list[ObjectTrack]:
    """Each sequence's ground-truth body and visibility with corrupted object rotations."""
    return [ObjectTrack.of(s, corrupt_rotations(s.object_rot, s.visibility, np.random.default_rng([seed, i])),
                           load_template(s.category).symmetry)
            for i, s in enumerate(seqs)]


def _errors(seqs: list[PoseSequence], predictions: list[np.ndarray]) -> np.ndarray:
    out = []
    for seq, pred in zip(seqs, predictions):
        out.append(load_template(seq.category).symmetry.error_deg(seq.object_rot, pred))
    return np.concatenate(out)


def occluded_error(seqs: list[PoseSequence], tracks: list[ObjectTrack], method: Infiller, below: float = 0.3) -> float:
    """Mean rotation error (degrees) on frames with visibility < ``below``: the validation score."""
    err = _errors(seqs, [method(t) for t in tracks])
    vis = np.concatenate([s.visibility for s in seqs])
    return float(err[vis < below].mean())


def run_benchmark(seqs: list[PoseSequence], methods: dict[str, Infiller], seed: int = 0) -> dict:
    """Per-method errors: ``rot_deg_vis_lt_0.3``, ``rot_deg_vis_ge_0.5``, ``rot_deg_all``, per-bin means
    over ``bin_edges``, and the time per frame in ms."""
    tracks = corrupted_tracks(seqs, seed)
    vis = np.concatenate([s.visibility for s in seqs])
    bins = np.clip(np.digitize(vis, BIN_EDGES[1:-1]), 0, len(BIN_EDGES) - 2)
    report: dict = {"frames": int(len(vis)), "sequences": len(seqs), "seed": seed, "bin_edges": BIN_EDGES.tolist(),
                    "bin_frames": np.bincount(bins, minlength=len(BIN_EDGES) - 1).tolist(), "methods": {}}
    for key, method in methods.items():
        t0 = time.perf_counter()
        preds = [method(t) for t in tracks]
        ms = 1000.0 * (time.perf_counter() - t0) / len(vis)
        err = _errors(seqs, preds)
        per_bin = [float(err[bins == b].mean()) if (bins == b).any() else None for b in range(len(BIN_EDGES) - 1)]
        report["methods"][key] = {
            "rot_deg_vis_lt_0.3": float(err[vis < 0.3].mean()),
            "rot_deg_vis_ge_0.5": float(err[vis >= 0.5].mean()),
            "rot_deg_all": float(err.mean()),
            "rot_deg_bins": per_bin,
            "ms_per_frame": ms,
        }
    return report


def format_table(report: dict) -> str:
    m = report["methods"]
    lines = [f"object rotation error (degrees, symmetry-aware) on {report['frames']} frames of "
             f"{report['sequences']} sequences",
             f"{'method':10s} {'vis<0.3':>8s} {'vis>=0.5':>9s} {'all':>7s} {'ms/frame':>9s}"]
    for k, v in m.items():
        lines.append(f"{k:10s} {v['rot_deg_vis_lt_0.3']:8.2f} {v['rot_deg_vis_ge_0.5']:9.2f} "
                     f"{v['rot_deg_all']:7.2f} {v['ms_per_frame']:9.3f}")
    edges = report["bin_edges"]
    lines.append("")
    lines.append("by visibility " + " ".join(f"{edges[i]:.1f}-{edges[i + 1]:.1f}".rjust(8) for i in range(len(edges) - 1)))
    lines.append("frames       " + " ".join(f"{n:8d}" for n in report["bin_frames"]))
    for k, v in m.items():
        lines.append(f"{k:12s} " + " ".join("       -" if e is None else f"{e:8.2f}" for e in v["rot_deg_bins"]))
    return "\n".join(lines)


def plot_errors(report: dict, path: Path) -> Path:
    """The paper's error-vs-occlusion figure: mean rotation error per visibility bin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(report["bin_edges"])
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for key, v in report["methods"].items():
        y = np.array([np.nan if e is None else e for e in v["rot_deg_bins"]])
        ax.plot(1.0 - centres, y, marker="o", label=key)
    ax.set_xlabel("occlusion (1 − visibility)")
    ax.set_ylabel("object rotation error (°)")
    ax.set_title(f"object rotation vs occlusion, {report['sequences']} sequences")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def save_report(report: dict, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1))
    return path
