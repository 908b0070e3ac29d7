"""`vistracker prefit`: SMPL-T (paper Sec. 3.2, Eq. 1) on a BEHAVE-layout sequence.

Reads the sequence's BODY_25 keypoints and intrinsics, fits one body with one shape to all
frames (or, with --baseline fixed-depth, each frame alone at 2.2 m as CHORE does) and
writes the results format, which `vistracker eval` scores against the sequence's gt.json.
--windowed runs the same fit as a live stream gets it: overlapping windows, warm-started.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def positive_seconds(text: str) -> float:
    """argparse type of a time bound: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from exc
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text}: must be positive")
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("prefit", help="fit the body in camera space to a sequence (SMPL-T)", description=__doc__)
    p.add_argument("--seq", type=Path, required=True, help="a BEHAVE-layout sequence folder")
    p.add_argument("--out", type=Path, required=True, help="results file (or folder: results.json in it)")
    p.add_argument("--baseline", choices=("fixed-depth",), help="run the per-frame fixed-depth baseline instead")
    p.add_argument("--frames", type=int, help="only the first N frames")
    p.add_argument("--windowed", action="store_true", help="fit over overlapping windows, as online")
    p.add_argument("--window", type=int,
                   help="windowed: frames per window (default: the prefit section of vistracker.yaml)")
    p.add_argument("--stride", type=int,
                   help="windowed: new frames per update (default: the prefit section of vistracker.yaml)")
    p.add_argument("--max-update-seconds", type=positive_seconds,
                   help="windowed: stop each update's fit at this time, as a live camera does (default: off, "
                        "the evaluations alone bound it and the result does not depend on the machine)")
    p.add_argument("--init", choices=("lifter", "mean-pose"), default="lifter",
                   help="per-frame initialisation: the shipped keypoint lifter, or an optimisation from the "
                        "prior's mean pose")
    p.add_argument("--smooth", action="store_true", help="SmoothNet over the fitted poses and translations")
    p.add_argument("--silhouette", type=float, default=0.0, metavar="W",
                   help="also fit the person masks (the body fills its silhouette; the shape with it) "
                        "at weight W (1 on real photographs: docs/prefit.md)")
    p.add_argument("--camera-height", type=float, metavar="M",
                   help="the camera's height above the floor, metres: fixes the body's monocular scale")
    p.add_argument("--camera-pitch", type=float, metavar="DEG",
                   help="the optical axis' angle below the horizon, degrees (a camera without roll): the "
                        "floor's normal, otherwise fitted to the feet")
    p.add_argument("--known-floor", action="store_true",
                   help="the camera's height and pitch from the sequence's info.json (the data engine writes them)")


def run(args: argparse.Namespace) -> int:
    import torch

    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.prefit.run import run_prefit
    from vistracker_ros.results import save_results

    method = "fixed-depth" if args.baseline else ("windowed" if args.windowed else "smplt")
    if args.smooth and not args.baseline:
        method += "+smooth"
    if args.max_update_seconds is not None and not args.windowed:
        print("vistracker prefit: --max-update-seconds bounds a window update: it needs --windowed", file=sys.stderr)
        return 2
    seq = BehaveSequence(args.seq)
    floor = seq.known_floor() if args.known_floor else {}
    floor = {"camera_height": args.camera_height if args.camera_height is not None else floor.get("camera_height"),
             "camera_pitch": args.camera_pitch if args.camera_pitch is not None else floor.get("camera_pitch")}
    results, info = run_prefit(seq, method, args.frames, args.init, args.window, args.stride,
                               max_update_seconds=args.max_update_seconds, silhouette=args.silhouette, **floor)
    out = save_results(results, args.out)
    extra = (f", window update median {info['update_seconds_median']:.2f} s, max {info['update_seconds_max']:.2f} s"
             if "updates" in info else "")
    print(f"{method}: {info['frames']} frames in {info['seconds']:.1f} s ({torch.get_num_threads()} threads{extra}) "
          f"→ {out}")
    if "ground_plane" in info:  # the floor term's plane (prefit/ground.py), camera frame
        plane = info["ground_plane"]
        print(f"floor: {-plane['offset']:.2f} m below the camera, normal ({', '.join(f'{x:.3f}' for x in plane['normal'])})")
    elif method != "fixed-depth":
        print("floor: no plane found (feet unseen, or too little spread across the floor): fitted without the floor term")
    return 0
