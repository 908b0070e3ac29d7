"""`vistracker train`: fit the learned parts that ship with the package.

  prior       the pose prior of the prefit, from a training split's ground-truth poses
  smoothnet   SmoothNet for object rotation, on predictor-like rotations of a training split
  hvop        HVOP-Net, on a training split's pose sequences, picked on a validation split
  lifter      the prefit's per-frame initialiser, 2D keypoints → body, on a training split's detections
  facing      the detector's check for people turned away, on `bench detector` copies of the splits
  segmenter   the detector's object masks, on a training split's frames, picked on a validation split
  sifnet      SIF-Net, on a training split's frames (labels precomputed once), picked on a validation split

Each writes the packaged file unless --out says otherwise. The networks resume from
--checkpoint when it exists and are deterministic for a seed.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_parser(sub) -> None:
    from vistracker_ros.data.behave import DETECTION_LAYOUTS

    p = sub.add_parser("train", help="reproduce the shipped learned components", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    tsub = p.add_subparsers(dest="train_command", metavar="WHAT", required=True)
    pr = tsub.add_parser("prior", help="the pose prior (Gaussian + joint limits) from ground-truth poses")
    pr.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences (gt.json each)")
    pr.add_argument("--out", type=Path, help="where to write it (default: the packaged file)")
    sn = tsub.add_parser("smoothnet", help="SmoothNet for object rotation or for SMPL-T")
    sn.add_argument("--target", choices=("object", "body"), default="object",
                    help="object: on predictor-like object rotations; body: on prefit results (--pred)")
    sn.add_argument("--data", type=Path, required=True, help="training split folder (gt.json each)")
    sn.add_argument("--pred", type=Path, help="body: folder of prefit results, PRED/SEQUENCE/results.json "
                                              "(what `vistracker bench prefit --methods smplt` writes in OUT/smplt)")
    sn.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
    sn.add_argument("--iterations", type=int, default=6000)
    sn.add_argument("--seed", type=int, default=0)
    sn.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")
    hv = tsub.add_parser("hvop", help="HVOP-Net")
    hv.add_argument("--data", type=Path, required=True, help="training split folder (gt.json each)")
    hv.add_argument("--val", type=Path, help="validation split folder; the weights with the lowest error "
                                             "on its frames with visibility < 0.3 are kept")
    hv.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
    hv.add_argument("--iterations", type=int, default=5000)
    hv.add_argument("--lr", type=float, default=5e-4)
    hv.add_argument("--seed", type=int, default=0)
    hv.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")
    li = tsub.add_parser("lifter", help="the prefit's keypoint lifter")
    li.add_argument("--data", type=Path, required=True, help="training split folder (BEHAVE layout with gt.json)")
    li.add_argument("--val", type=Path, help="validation split folder; the best weights on it are kept")
    li.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
    li.add_argument("--iterations", type=int, default=12000)
    li.add_argument("--layout", default="body25", choices=list(DETECTION_LAYOUTS),
                    help="the keypoints it reads: OpenPose BODY_25, or MediaPipe's 33 landmarks (in `bench detector` "
                         "copies of the splits)")
    li.add_argument("--seed", type=int, default=0)
    li.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")
    # The detector's two small networks take the same arguments.
    for name, helptext, data_help, every, iterations in (
            ("facing", "the detector's check for people turned away (MediaPipe's mirrored back views)",
             "a `bench detector` copy of the training split (OUT/detected: the detector's keypoints and masks)",
             10, 2000),
            ("segmenter", "the detector's object masks from the expected mask and the image",
             "training split folder, e.g. BENCH/train", 2, 4000)):
        dn = tsub.add_parser(name, help=helptext)
        dn.add_argument("--data", type=Path, required=True, help=data_help)
        dn.add_argument("--val", type=Path, help="the same of the validation split; the best weights on it are kept")
        dn.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file)")
        dn.add_argument("--every", type=int, default=every, help=f"every N-th frame of each sequence (default {every})")
        dn.add_argument("--iterations", type=int, default=iterations)
        dn.add_argument("--seed", type=int, default=0)
        dn.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")
    sf = tsub.add_parser("sifnet", help="SIF-Net (object pose, visibility and contacts per frame)")
    sf.add_argument("--data", type=Path, nargs="+", required=True,
                    help="training split folder(s) (BEHAVE layout with gt.json), e.g. the benchmark's train split "
                         "and `vistracker data synth` folders")
    sf.add_argument("--val", type=Path, help="validation split folder; the weights with the lowest loss on it are kept")
    sf.add_argument("--out", type=Path, help="where to write the weights (default: the packaged file; "
                                             "with --no-conditioning: the packaged ablation file)")
    sf.add_argument("--cache", type=Path, help="folder of the precomputed frames, for one --data folder (default: "
                                               "next to each, DATA_sifnet_ENCODER; reused when it exists)")
    sf.add_argument("--pred", type=Path, help="prefit results of the one --data folder (PRED/SEQUENCE/results.json) "
                                              "as the conditioning bodies (default: ground truth perturbed like them)")
    sf.add_argument("--encoder", choices=("lite0", "scratch"), default="lite0")
    sf.add_argument("--no-conditioning", action="store_true", help="the ablation: no SMPL-T triplane")
    sf.add_argument("--floor", action="store_true", help="the floor under the SMPL-T bodies as a depth cue (sifnet/"
                                                         "floor.py; tried, not shipped: docs/sifnet.md)")
    sf.add_argument("--ray-points", type=float, default=0.0, metavar="SHARE",
                    help="share of each frame's query points on the camera's rays through the object, off its depth "
                         "(sifnet/labels.py; 0.15 with --floor in docs/sifnet.md; its frames are prepared in "
                         "DATA_sifnet_ENCODER_raysPERCENT)")
    sf.add_argument("--every", type=int, default=5, help="use every N-th frame of each training sequence (default 5)")
    sf.add_argument("--iterations", type=int, default=8000)
    sf.add_argument("--seed", type=int, default=0)
    sf.add_argument("--workers", type=int, default=2, help="processes preparing the frames")
    sf.add_argument("--checkpoint", type=Path, help="resumable training state (default: OUT.ckpt)")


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
    from vistracker_ros.body import BodyParams
    from vistracker_ros.hvop.sequences import load_split
    from vistracker_ros.results import load_results
    from vistracker_ros.smoothnet import SMOOTHNET_BODY_PATH, SMOOTHNET_OBJECT_PATH, body_channels
    from vistracker_ros.smoothnet.train import SmoothNetTrainConfig, train_body_smoothnet, train_object_smoothnet

    cfg = SmoothNetTrainConfig(iterations=args.iterations, seed=args.seed)
    if args.target == "object":
        out = args.out or SMOOTHNET_OBJECT_PATH
        seqs = load_split(args.data)
        train_object_smoothnet(seqs, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
        print(f"SmoothNet (object rotation) from {len(seqs)} sequences written to {out}")
        return 0
    if args.pred is None:
        raise FileNotFoundError("--target body needs --pred, the folder of prefit results on the training split")
    out = args.out or SMOOTHNET_BODY_PATH
    pairs = []
    for pred_file in sorted(args.pred.glob("*/results.json")):
        gt_file = args.data / pred_file.parent.name / "gt.json"
        pred, gt = load_results(pred_file), load_results(gt_file)
        by_name = {f.name: f for f in pred.frames if f.valid and f.body is not None}
        gt_frames = [f for f in gt.frames if f.name in by_name]
        p = BodyParams.from_numpy(pred.stacked_body([by_name[f.name] for f in gt_frames]))
        g = BodyParams.from_numpy(gt.stacked_body(gt_frames))
        pairs.append((*body_channels(p), *body_channels(g)))
    if not pairs:
        raise FileNotFoundError(f"{args.pred}: no SEQUENCE/results.json prefit results")
    train_body_smoothnet(pairs, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
    print(f"SmoothNet (SMPL-T) from {len(pairs)} prefit sequences written to {out}")
    return 0


def _hvop(args) -> int:
    import torch

    from vistracker_ros.hvop import HVOP_PATH, HVOPInfill, load_split
    from vistracker_ros.hvop.benchmark import corrupted_tracks, occluded_error
    from vistracker_ros.hvop.train import HvopTrainConfig, train_hvop
    from vistracker_ros.smoothnet import load_smoothnet

    torch.set_num_threads(int(os.environ.get("VISTRACKER_THREADS", "2")))
    out = args.out or HVOP_PATH
    seqs = load_split(args.data)
    validate = None
    if args.val is not None:
        val = load_split(args.val)
        tracks = corrupted_tracks(val, seed=1)
        smoother = load_smoothnet()
        validate = lambda net: occluded_error(val, tracks, HVOPInfill(net, smoother))  # noqa: E731
    cfg = HvopTrainConfig(iterations=args.iterations, seed=args.seed, lr=args.lr)
    train_hvop(seqs, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"), validate=validate)
    print(f"HVOP-Net from {len(seqs)} sequences written to {out}")
    return 0


def _lifter(args) -> int:
    import torch

    from vistracker_ros.prefit.lifter import LIFTER_PATH, LifterTrainConfig, load_lifter_data, train_lifter

    torch.set_num_threads(int(os.environ.get("VISTRACKER_THREADS", "2")))
    out = args.out or (LIFTER_PATH if args.layout == "body25" else LIFTER_PATH.with_name(f"lifter_anny_{args.layout}.pt"))
    train = load_lifter_data(args.data, args.layout)
    val = load_lifter_data(args.val, args.layout) if args.val else None
    cfg = LifterTrainConfig(iterations=args.iterations, seed=args.seed, layout=args.layout)
    train_lifter(train, val, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
    print(f"keypoint lifter from {len(train.features)} frames written to {out}")
    return 0


def _detector_network(args) -> int:
    """`train facing` and `train segmenter`."""
    import torch

    from vistracker_ros.detection import facing, segmenter

    torch.set_num_threads(int(os.environ.get("VISTRACKER_THREADS", "2")))
    path, train, what = {"facing": (facing.FACING_PATH, facing.train_facing, "facing classifier"),
                         "segmenter": (segmenter.SEGMENTER_PATH, segmenter.train_segmenter, "object segmenter")
                         }[args.train_command]
    out = args.out or path
    result = train(args.data, args.val, out, args.every, args.iterations, seed=args.seed,
                   checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
    figures = ", ".join(f"{k.replace('_', ' ')} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                        for k, v in result.items() if v is not None)
    print(f"{what} ({figures}) written to {out}")
    return 0


def _sifnet(args) -> int:
    import time

    import torch

    from vistracker_ros.errors import TrainingError
    from vistracker_ros.sifnet.dataset import build_cache, load_cache
    from vistracker_ros.sifnet.model import SIFNET_ABLATION_PATH, SIFNET_PATH
    from vistracker_ros.sifnet.train import SifNetTrainConfig, train_sifnet

    torch.set_num_threads(int(os.environ.get("VISTRACKER_THREADS", "2")))
    out = args.out or (SIFNET_ABLATION_PATH if args.no_conditioning else SIFNET_PATH)
    rank = int(os.environ.get("RANK", "0"))

    if len(args.data) > 1 and (args.cache or args.pred):
        raise TrainingError("--cache and --pred name the files of one --data folder; give one, or leave them out")

    def prepared(split: Path, every: int, cache: Path | None = None, pred: Path | None = None) -> list[Path]:
        rays = f"_rays{round(100 * args.ray_points)}" if args.ray_points else ""   # each share its own folder
        cache = cache or split.parent / f"{split.name}_sifnet_{args.encoder}{rays}"
        if rank == 0:  # under torchrun the others wait for rank 0's files
            return build_cache(split, cache, args.encoder, every, pred=pred, seed=args.seed, workers=args.workers,
                               ray_share=args.ray_points)
        while not (cache / "done").exists():
            time.sleep(5)
        return sorted(cache.glob("*.npz"))

    train_files = [f for split in args.data for f in prepared(split, args.every, args.cache, args.pred)]
    val = load_cache(prepared(args.val, 2 * args.every)) if args.val else None
    train = load_cache(train_files)
    cfg = SifNetTrainConfig(iterations=args.iterations, seed=args.seed, encoder=args.encoder,
                            conditioning=not args.no_conditioning, floor=args.floor)
    train_sifnet(train, val, out, cfg, checkpoint=args.checkpoint or out.with_suffix(".ckpt"))
    if rank == 0:
        print(f"SIF-Net from {len(train['points'])} frames written to {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"prior": _prior, "smoothnet": _smoothnet, "hvop": _hvop, "lifter": _lifter, "facing": _detector_network,
            "segmenter": _detector_network, "sifnet": _sifnet}[args.train_command](args)
