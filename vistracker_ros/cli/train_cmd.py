"""`vistracker train`: fit the learned parts that ship with the package.

  prior       the pose prior of the prefit, from a training split's ground-truth poses
  smoothnet   SmoothNet for object rotation, on predictor-like rotations of a training split
  hvop        HVOP-Net, on a training split's pose sequences, picked on a validation split

Each writes the packaged file unless --out says otherwise. The networks resume from
--checkpoint when it exists and are deterministic for a seed.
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
    sn = tsub.add_parser("smoothnet", help="SmoothNet for object rotation")
    sn.add_argument("--data", type=Path, required=True, help="training split folder (gt.json each)")
    sn.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
    sn.add_argument("--iterations", type=int, default=6000)
    sn.add_argument("--seed", type=int, default=0)
    sn.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")
    hv = tsub.add_parser("hvop", help="HVOP-Net")
    hv.add_argument("--data", type=Path, required=True, help="training split folder (gt.json each)")
    hv.add_argument("--val", type=Path, help="validation split folder; the weights with the lowest error "
                                             "on its frames with visibility < 0.3 are kept")
    hv.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
    hv.add_argument("--iterations", type=int, default=7000)
    hv.add_argument("--seed", type=int, default=0)
    hv.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")


def _prior(args) -> int:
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


def _smoothnet(args) -> int:
    from vistracker_ros.hvop.sequences import load_split
    from vistracker_ros.smoothnet import SMOOTHNET_OBJECT_PATH
    from vistracker_ros.smoothnet.train import SmoothNetTrainConfig, train_object_smoothnet

    out = args.out or SMOOTHNET_OBJECT_PATH
    seqs = load_split(args.data)
    cfg = SmoothNetTrainConfig(iterations=args.iterations, seed=args.seed)
    train_object_smoothnet(seqs, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
    print(f"SmoothNet (object rotation) from {len(seqs)} sequences written to {out}")
    return 0


def _hvop(args) -> int:
    import torch

    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, load_split
    from vistracker_ros.hvop.benchmark import corrupted_tracks, occluded_error
    from vistracker_ros.hvop.train import HvopTrainConfig, train_hvop
    from vistracker_ros.smoothnet import load_smoothnet

    torch.set_num_threads(2)
    out = args.out or HVOP_PATH
    seqs = load_split(args.data)
    validate = None
    if args.val is not None:
        val = load_split(args.val)
        tracks = corrupted_tracks(val, seed=1)
        smoother = load_smoothnet()
        validate = lambda net: occluded_error(val, tracks, HVOPInfill(net, smoother))  # noqa: E731
    cfg = HvopTrainConfig(iterations=args.iterations, seed=args.seed)
    train_hvop(seqs, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"), validate=validate)
    print(f"HVOP-Net from {len(seqs)} sequences written to {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"prior": _prior, "smoothnet": _smoothnet, "hvop": _hvop}[args.train_command](args)
