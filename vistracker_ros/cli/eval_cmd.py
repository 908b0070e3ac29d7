"""`vistracker eval`: the paper's metrics of a prediction against ground truth."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("eval", help="evaluate results against ground truth (Chamfer w=1/w=10, rotation, ...)",
                       description=__doc__)
    p.add_argument("--pred", required=True, help="results file, or a folder holding one")
    p.add_argument("--gt", required=True, help="ground-truth results file, or a folder holding one")
    p.add_argument("--window-seconds", type=float, default=None,
                   help="sliding-window Procrustes span in seconds (default from config: 10)")
    p.add_argument("--samples", type=int, default=None, help="area samples per mesh (default 10000)")
    p.add_argument("--json", type=Path, default=None, help="write the metrics here as JSON")
    p.add_argument("--config", type=Path, default=None, help="configuration file (default: installed)")


def _finite_or_none(value):
    return None if isinstance(value, float) and math.isnan(value) else value


def run(args: argparse.Namespace) -> int:
    from vistracker_ros.config import load_config
    from vistracker_ros.evaluation import evaluate, format_table
    from vistracker_ros.results import load_results

    cfg = load_config(args.config).get("evaluation", {})
    window = args.window_seconds if args.window_seconds is not None else float(cfg.get("window_seconds", 10.0))
    samples = args.samples if args.samples is not None else int(cfg.get("samples", 10_000))
    pred, gt = load_results(args.pred), load_results(args.gt)
    report = evaluate(pred, gt, window_seconds=window, samples=samples)
    print(format_table(report, method=Path(args.pred).stem))
    if report.missing_frames:
        print(f"missing frames: {', '.join(report.missing_frames[:20])}" + (" ..." if len(report.missing_frames) > 20 else ""))
    if args.json is not None:
        doc = {k: _finite_or_none(v) for k, v in report.metrics.items()}
        doc.update(missing_frames=report.missing_frames, per_frame=report.per_frame)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1))
    return 0
