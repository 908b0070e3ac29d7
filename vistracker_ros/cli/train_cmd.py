"""`vistracker train`: fit the learned parts that ship with the package.

  prior   the pose prior of the prefit, from a training split's ground-truth poses
"""
from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="reproduce the shipped learned components", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    tsub = p.add_subparsers(dest="train_command", metavar="WHAT", required=True)
    pr = tsub.add_parser("prior", help="the pose prior (Gaussian + joint limits) from ground-truth poses")
    pr.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences (gt.json each)")
    pr.add_argument("--out", type=Path, help="where to write it (default: the packaged file)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vistracker_ros.prefit import PRIOR_PATH, learn_prior
    from vistracker_ros.results import load_results

    files = sorted(args.data.glob("*/gt.json"))
    if not files:
        raise FileNotFoundError(f"{args.data}: no sequence folders with gt.json")
    poses = []
    for n, path in enumerate(files, 1):
        poses.append(load_results(path).stacked_body()["body_pose"])
        print(f"\r[{n}/{len(files)}] {path.parent.name}", end="", flush=True)
    poses = np.concatenate(poses)
    prior = learn_prior(poses)
    out = args.out or PRIOR_PATH
    prior.save(out)
    print(f"\npose prior from {len(poses)} frames of {len(files)} sequences written to {out}")
    return 0
