"""`vistracker prefit`: SMPL-T (paper Sec. 3.2, Eq. 1) on a BEHAVE-layout sequence.

Reads the sequence's BODY_25 keypoints and intrinsics, fits one body with one shape to all
frames (or, with --baseline fixed-depth, each frame alone at 2.2 m as CHORE does) and
writes the results format, which `vistracker eval` scores against the sequence's gt.json.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("prefit", help="fit the body in camera space to a sequence (SMPL-T)", description=__doc__)
    p.add_argument("--seq", type=Path, required=True, help="a BEHAVE-layout sequence folder")
    p.add_argument("--out", type=Path, required=True, help="results file (or folder: results.json in it)")
    p.add_argument("--baseline", choices=("fixed-depth",), help="run the per-frame fixed-depth baseline instead")
    p.add_argument("--frames", type=int, help="only the first N frames")


def run(args: argparse.Namespace) -> int:
    import torch

    from vistracker_ros.body import create_body_model
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit import PosePrior, PrefitConfig, fit_fixed_depth, fit_sequence
    from vistracker_ros.results import FrameResult, Results, save_results

    seq = BehaveSequence(args.seq)
    keypoints = seq.keypoints()[:args.frames]
    names = seq.frames[:len(keypoints)]
    model = create_body_model("anny", "fitting")
    prior, cfg = PosePrior.load(), PrefitConfig()
    t0 = time.perf_counter()
    if args.baseline == "fixed-depth":
        params = fit_fixed_depth(model, keypoints, seq.intrinsics, prior, cfg)
    else:
        params, _ = fit_sequence(model, keypoints, seq.intrinsics, prior, cfg)
    seconds = time.perf_counter() - t0
    arrays = params.numpy()
    gt = seq.ground_truth()
    results = Results(body_model="anny", object_category=seq.object_category,
                      object_template=seq.object_template, fps=seq.fps)
    stamps = {f.name: f.stamp_ns for f in gt.frames} if gt else {}
    for i, name in enumerate(names):
        stamp = stamps.get(name, int(round(float(name[1:]) * 1e9)))
        results.frames.append(FrameResult(name=name, stamp_ns=stamp, body={k: arrays[k][i] for k in arrays}))
    out = save_results(results, args.out)
    print(f"{'fixed-depth baseline' if args.baseline else 'SMPL-T'}: {len(names)} frames in {seconds:.1f} s "
          f"({torch.get_num_threads()} threads) → {out}")
    return 0
