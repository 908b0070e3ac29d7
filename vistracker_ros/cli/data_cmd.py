"""`vistracker data`: generate interaction sequences in the BEHAVE layout and the benchmark.

  synth      N sequences of T frames from a seed
  benchmark  the fixed train / val / test splits (small or full); resumable
  summary    frames, objects, visibility histogram and contact statistics per split
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from vistracker_ros.objects import CATEGORIES


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--size takes WxH, e.g. 640x480, not {text!r}") from exc
    if w < 32 or h < 32:
        raise argparse.ArgumentTypeError(f"--size {text}: at least 32x32")
    return w, h


def add_parser(sub) -> None:
    p = sub.add_parser("data", help="generate synthetic interaction sequences and the benchmark", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    s = dsub.add_parser("synth", help="generate N sequences from a seed")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--sequences", type=int, default=4)
    s.add_argument("--frames", type=int, default=300)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--objects", nargs="+", choices=CATEGORIES, metavar="CATEGORY", help="object categories (default: all 20)")
    s.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (default 640x480)")
    s.add_argument("--workers", type=int, default=2, help="processes (default 2, one per core here)")
    b = dsub.add_parser("benchmark", help="write the train/val/test splits")
    b.add_argument("--out", type=Path, required=True)
    b.add_argument("--scale", choices=("small", "full"), default="small")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--size", type=_size, default=(640, 480))
    b.add_argument("--splits", nargs="+", choices=("train", "val", "test"), default=["train", "val", "test"])
    b.add_argument("--workers", type=int, default=2)
    t = dsub.add_parser("to-bag", help="write a sequence's camera topics to a rosbag2 bag (.mcap: MCAP)")
    t.add_argument("seq", type=Path, help="a BEHAVE-layout sequence folder")
    t.add_argument("bag", type=Path, help="the bag to write (a rosbag2 folder; MCAP storage for a .mcap name)")
    t.add_argument("--frames", type=int, help="only the first N frames")
    m = dsub.add_parser("summary", help="statistics of generated sequences (a benchmark or a synth folder)")
    m.add_argument("root", type=Path)
    m.add_argument("--json", type=Path, help="also write the summary here")


def _report(result: dict) -> None:
    if result["frames"]:
        print(f"generated {result['frames']} frames in {result['seconds']:.1f} s: "
              f"{result['frames'] / result['seconds']:.1f} frames per second")


def _print_summary(name: str, s: dict) -> None:
    print(f"{name}: {s['sequences']} sequences, {s['frames']} frames, {s['num_objects']} objects, "
          f"{len(s['programs'])} programs")
    edges = s["visibility_bins"]
    hist = "  ".join(f"[{a:.1f},{b:.1f}) {n}" for a, b, n in zip(edges[:-1], edges[1:], s["visibility_hist"]))
    print(f"  visibility: {hist}")
    print(f"  visibility < 0.5: {100 * s['frac_visibility_lt_0.5']:.1f} %   < 0.2: {100 * s['frac_visibility_lt_0.2']:.1f} %")
    print(f"  hand contacts: {s['hand_contact_frames']} hand-frames, {100 * s['hand_contact_within_2cm']:.1f} % within 2 cm "
          f"(median {s['hand_contact_cm_median']:.2f} cm)")
    print(f"  interpenetration < 2 cm: {100 * s['frac_penetration_lt_2cm']:.1f} % of frames (95th percentile "
          f"{s['penetration_cm_p95']:.2f} cm)")


def _collect(root: Path) -> dict:
    """Statistics of every finished sequence under root, grouped by split folder."""
    groups: dict[str, dict] = {}
    for stats in sorted(root.rglob("stats.json")):
        seq = stats.parent
        group = seq.parent.name if seq.parent != root else root.name
        groups.setdefault(group, {})[seq.name] = json.loads(stats.read_text())
    if not groups:
        raise FileNotFoundError(f"{root}: no generated sequences (no stats.json below it)")
    return groups


def run(args: argparse.Namespace) -> int:
    import signal
    import sys

    from vistracker_ros.data.engine import benchmark_plan, run_jobs, summarise, synth_jobs

    # SIGTERM unwinds like Ctrl-C, so the worker pool is terminated rather than orphaned;
    # a re-run resumes from the finished sequences.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))

    if args.data_command == "synth":
        jobs = synth_jobs(args.sequences, args.frames, args.seed, args.objects)
        result = run_jobs(jobs, args.out, args.size, args.workers)
        _report(result)
        return 0
    if args.data_command == "benchmark":
        plan = benchmark_plan(args.scale, args.seed)
        t0 = time.perf_counter()
        summary = {}
        for split in args.splits:
            print(f"== {split}: {len(plan[split])} sequences")
            result = run_jobs(plan[split], args.out / split, args.size, args.workers)
            _report(result)
            summary[split] = summarise(result["stats"])
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
        for split, s in summary.items():
            _print_summary(split, s)
        print(f"benchmark written to {args.out} in {time.perf_counter() - t0:.0f} s (summary in {args.out}/summary.json)")
        return 0
    if args.data_command == "to-bag":
        from vistracker_ros.data.behave import BehaveSequence
        from vistracker_ros.nodes.sources import CAMERA_TOPICS, sequence_to_bag

        n = sequence_to_bag(BehaveSequence(args.seq), args.bag, args.frames)
        print(f"{n} frames of {args.seq} → {args.bag} (topics {', '.join('/' + t for t in CAMERA_TOPICS)})")
        return 0
    groups = _collect(args.root)
    summary = {g: summarise(stats) for g, stats in groups.items()}
    for g, s in summary.items():
        _print_summary(g, s)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1))
    return 0
