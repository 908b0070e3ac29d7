"""`vistracker bench`: the benchmarks whose figures the issues and the README quote.

  hvop   object rotation error vs visibility for HVOP-Net, SLERP, SmoothNet and the raw input
"""
from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark over a generated split", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    hv = bsub.add_parser("hvop", help="HVOP-Net and its baselines on corrupted object rotations")
    hv.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences (gt.json each)")
    hv.add_argument("--json", type=Path, help="write the figures here")
    hv.add_argument("--plot", type=Path, help="error-vs-occlusion PNG (default: next to --json, else hvop_bench.png)")
    hv.add_argument("--seed", type=int, default=0, help="seed of the input corruption")
    hv.add_argument("--weights", type=Path, help="HVOP-Net weights (default: the packaged ones)")


def _hvop(args) -> int:
    import torch

    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, RawInput, SlerpInfill, SmoothNetInfill, load_hvop, load_split
    from vistracker_ros.hvop.benchmark import format_table, plot_errors, run_benchmark, save_report
    from vistracker_ros.smoothnet import load_smoothnet

    torch.set_num_threads(1)  # timings per frame on one core, as a node would run
    seqs = load_split(args.data)
    smoother = load_smoothnet()
    methods = {
        "hvop": HVOPInfill(load_hvop(args.weights or HVOP_PATH), smoother),
        "slerp": SlerpInfill(),
        "smoothnet": SmoothNetInfill(smoother),
        "raw": RawInput(),
    }
    report = run_benchmark(seqs, methods, seed=args.seed)
    print(format_table(report))
    if args.json:
        save_report(report, args.json)
        print(f"figures written to {args.json}")
    plot = args.plot or (args.json.with_suffix(".png") if args.json else Path("hvop_bench.png"))
    plot_errors(report, plot)
    print(f"plot written to {plot}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"hvop": _hvop}[args.bench_command](args)
