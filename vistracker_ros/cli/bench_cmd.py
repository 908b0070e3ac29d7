"""`vistracker bench`: the benchmarks whose figures the issues and the README quote.

  detector the built-in detector (keypoints, person and object masks) against the engine's and a real photograph
  hvop     object rotation error vs visibility for HVOP-Net, SLERP, SmoothNet and the raw input
  pipeline the whole method (prefit → SIF-Net → HVOP-Net → joint optimisation) and its ablations
  prefit   SMPL-T (batch, windowed, with SmoothNet) and the fixed-depth baseline: Chamfer, accel, speed
  sifnet   SIF-Net's object pose, visibility and contacts from the image, with and without SMPL-T
  soak     a long live stream through the graph: memory growth, latency drift, frames in and out
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from vistracker_ros.cli.prefit_cmd import positive_seconds


KNOWN_FLOOR_HELP = ("tell the prefit each sequence's camera height and pitch (info.json; the data engine writes "
                    "them), as a robot's TF would: they fix the body's monocular scale (docs/prefit.md)")


def add_parser(sub) -> None:
    from vistracker_ros.data.behave import DETECTION_LAYOUTS
    from vistracker_ros.prefit.run import METHODS

    p = sub.add_parser("bench", help="run a benchmark over a generated split", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    hv = bsub.add_parser("hvop", help="HVOP-Net and its baselines on corrupted object rotations")
    hv.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences (gt.json each)")
    hv.add_argument("--json", type=Path, help="write the figures here")
    hv.add_argument("--plot", type=Path, help="error-vs-occlusion PNG (default: next to --json, else hvop_bench.png)")
    hv.add_argument("--seed", type=int, default=0, help="seed of the input corruption")
    hv.add_argument("--weights", type=Path, help="HVOP-Net weights (default: the packaged ones)")
    pf = bsub.add_parser("prefit", help="SMPL-T and the fixed-depth baseline over a split")
    pf.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences")
    pf.add_argument("--out", type=Path, required=True, help="folder for the results (resumes from it)")
    pf.add_argument("--methods", nargs="+", default=["smplt", "smplt+smooth", "windowed", "fixed-depth"],
                    choices=METHODS, metavar="METHOD", help=f"any of {', '.join(METHODS)}")
    pf.add_argument("--sequences", type=int, help="only the first N sequences")
    pf.add_argument("--frames", type=int, help="only the first N frames of each")
    pf.add_argument("--workers", type=int, default=2)
    pf.add_argument("--max-update-seconds", type=positive_seconds,
                    help="windowed methods: stop each update's fit at this time, as a live camera does; the "
                         "figures then depend on the machine's speed (run with --workers 1, into a new --out)")
    pf.add_argument("--silhouette", type=float, default=0.0, metavar="W",
                    help="also fit the person masks at weight W (the batch and windowed fits; results in "
                         "OUT/METHOD+maskW)")
    pf.add_argument("--layout", default="body25", choices=list(DETECTION_LAYOUTS),
                    help="the keypoints fitted: OpenPose BODY_25, or MediaPipe's 33 landmarks (in a `bench detector` "
                         "copy; results in OUT/METHOD@mediapipe33)")
    pf.add_argument("--lifter", type=Path, help="the lifter's weights (default: the packaged BODY_25 lifter, which "
                                                "reads other layouts mapped to BODY_25); another lifter, another --out")
    pf.add_argument("--known-floor", action="store_true", help=KNOWN_FLOOR_HELP + "; results in OUT/METHOD+floor")
    pf.add_argument("--json", type=Path, help="write the figures here (default OUT/prefit_bench.json)")
    sf = bsub.add_parser("sifnet", help="SIF-Net (and HVOP-Net after it) over a split, with the ablation")
    sf.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences")
    sf.add_argument("--out", type=Path, help="folder for the prefit's and SIF-Net's results (resumes from it; "
                                             "default: DATA_sifnet_bench)")
    sf.add_argument("--weights", type=Path, help="SIF-Net weights (default: the packaged ones)")
    sf.add_argument("--ablation", type=Path, help="weights without SMPL-T conditioning (default: the packaged "
                                                  "ones; 'none' to skip)")
    sf.add_argument("--sequences", type=int, help="only the first N sequences")
    sf.add_argument("--frames", type=int, help="only the first N frames of each")
    sf.add_argument("--known-floor", action="store_true", help=KNOWN_FLOOR_HELP + "; into a new --out")
    sf.add_argument("--json", type=Path, help="write the figures here (default OUT/sifnet_bench.json)")
    sf.add_argument("--plot", type=Path, help="rotation error vs visibility PNG (default: next to the JSON)")
    sf.add_argument("--real", type=Path, help="also a real photograph in the CHORE sample layout (e.g. "
                                              "shared/real_samples/coco_basketball): IoU of the projected object")
    sf.add_argument("--real-object", default="basketball", help="the real photograph's object category")
    pl = bsub.add_parser("pipeline", help="the whole method and its ablations over a split, by the paper's protocol")
    pl.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences")
    pl.add_argument("--out", type=Path, required=True, help="folder for every stage's results (resumes from it; "
                                                            "the prefit's and SIF-Net's as `bench sifnet` writes them)")
    from vistracker_ros.joint_optimisation.benchmark import PIPELINE_METHODS
    pl.add_argument("--methods", nargs="+", default=list(PIPELINE_METHODS), choices=PIPELINE_METHODS, metavar="METHOD",
                    help=f"any of {', '.join(PIPELINE_METHODS)}")
    pl.add_argument("--weights", type=Path, help="SIF-Net weights (default: the packaged ones)")
    pl.add_argument("--sequences", type=int, help="only the first N sequences")
    pl.add_argument("--frames", type=int, help="only the first N frames of each")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an object-stage setting (joint_optimisation.ObjectStageConfig), e.g. w_silhouette=3; "
                         "use a new --out for each")
    pl.add_argument("--no-body-stage", action="store_true",
                    help="the batch methods without the joint optimisation's body stage (Eq. 3); another --out")
    pl.add_argument("--known-floor", action="store_true", help=KNOWN_FLOOR_HELP + "; into a new --out")
    pl.add_argument("--json", type=Path, help="write the figures here (default OUT/metrics.json)")
    dt = bsub.add_parser("detector", help="the built-in detector against the engine's keypoints and masks")
    dt.add_argument("--data", type=Path, required=True, help="a split folder of generated sequences")
    dt.add_argument("--out", type=Path, required=True, help="folder for the detected copies (resumes from it)")
    dt.add_argument("--sequences", type=int, help="only the first N sequences")
    dt.add_argument("--frames", type=int, help="only the first N frames of each")
    dt.add_argument("--real", type=Path, help="also a real photograph in the CHORE sample layout (e.g. "
                                              "shared/real_samples/coco_basketball): keypoints vs OpenPose, mask IoU")
    dt.add_argument("--prefit", action="store_true", help="also the windowed prefit on the detector's keypoints "
                                                          "beside the engine's (SMPL CD)")
    dt.add_argument("--tracking-confidence", type=float, help="MediaPipe's min_tracking_confidence (default: the "
                                                              "detector node's, 0.7)")
    dt.add_argument("--no-facing", action="store_true", help="without the facing check (MediaPipe's sides as they "
                                                              "come)")
    dt.add_argument("--grabcut", action="store_true", help="the object's masks by GrabCut, not the learned "
                                                            "segmenter")
    dt.add_argument("--json", type=Path, help="write the figures here (default OUT/detector_bench.json)")
    sk = bsub.add_parser("soak", help="a sequence looped as a live camera through the graph for a long time")
    sk.add_argument("--source", required=True, help="behave:DIR, the sequence to loop")
    sk.add_argument("--minutes", type=float, default=30.0)
    sk.add_argument("--fps", type=float, help="camera rate (default: the sequence's)")
    sk.add_argument("--frames", type=int, default=60, help="frames of the sequence in the loop (held in memory)")
    sk.add_argument("--every", type=float, default=60.0, help="seconds between samples")
    sk.add_argument("--processes", action="store_true", help="one process per node")
    sk.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="passed to `vistracker run --set` (repeatable)")
    sk.add_argument("--json", type=Path, help="write the figures here")


def _hvop(args) -> int:
    import torch

    from vistracker_ros.hvop import (HVOP_PATH, HeadingSlerpInfill, HVOPInfill, RawInput, SlerpInfill,
                                     SmoothNetInfill, load_hvop, load_split)
    from vistracker_ros.hvop.benchmark import format_table, plot_errors, run_benchmark, save_report
    from vistracker_ros.smoothnet import load_smoothnet

    torch.set_num_threads(1)  # timings per frame on one core, as a node would run
    seqs = load_split(args.data)
    smoother = load_smoothnet()
    methods = {
        "hvop": HVOPInfill(load_hvop(args.weights or HVOP_PATH), smoother),
        "slerp": SlerpInfill(),
        "slerp_heading": HeadingSlerpInfill(),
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


def _prefit(args) -> int:
    from vistracker_ros.prefit.benchmark import format_prefit_table, run_prefit_benchmark
    report = run_prefit_benchmark(args.data, args.out, args.methods, args.sequences, args.frames, args.workers,
                                  max_update_seconds=args.max_update_seconds, silhouette=args.silhouette,
                                  layout=args.layout, lifter=args.lifter, known_floor=args.known_floor)
    print(format_prefit_table(report))
    path = args.json or args.out / "prefit_bench.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"figures written to {path}")
    return 0


def _sifnet(args) -> int:
    import torch

    from vistracker_ros.sifnet.benchmark import format_sifnet_table, plot_sifnet, run_sifnet_benchmark
    from vistracker_ros.sifnet.model import SIFNET_ABLATION_PATH, SIFNET_PATH

    torch.set_num_threads(2)  # the stage's time per frame at 2 threads, as the issue measures it
    out = args.out or args.data.parent / f"{args.data.name}_sifnet_bench"
    weights = {"sifnet": args.weights or SIFNET_PATH}
    if str(args.ablation) != "none":
        weights["no_smplt"] = args.ablation or SIFNET_ABLATION_PATH
    report = run_sifnet_benchmark(args.data, out, weights, args.sequences, args.frames, known_floor=args.known_floor)
    if args.real is not None:
        from vistracker_ros.sifnet.benchmark import real_sample_iou

        report["real_sample"] = real_sample_iou(args.real, args.real_object, weights["sifnet"], out / "real_sample")
    print(format_sifnet_table(report))
    if "real_sample" in report:
        r = report["real_sample"]
        print(f"real photograph {r['sample']}: IoU of the projected {r['category']} with its mask {r['iou']:.3f}"
              + (f" (SIF-Net), {r['iou_joint']:.3f} after the object stage" if "iou_joint" in r else ""))
    path = args.json or out / "sifnet_bench.json"
    path.write_text(json.dumps(report, indent=1))
    plot = plot_sifnet(report, args.plot or path.with_suffix(".png"))
    print(f"figures written to {path}, plot to {plot}")
    return 0


def _pipeline(args) -> int:
    import os

    import torch

    from vistracker_ros.joint_optimisation.benchmark import (config_with, format_pipeline_table, metric_noise,
                                                            occlusion_errors, plot_occlusion, run_pipeline_benchmark)

    torch.set_num_threads(int(os.environ.get("VISTRACKER_THREADS", "2")))
    from vistracker_ros.joint_optimisation.body_stage import BodyStageConfig

    report = run_pipeline_benchmark(args.data, args.out, args.methods, args.sequences, args.frames,
                                    config_with(args.set), args.weights,
                                    body=None if args.no_body_stage else BodyStageConfig(), known_floor=args.known_floor)
    report["occlusion"] = occlusion_errors(args.data, args.out, list(report["methods"]), report["sequences"])
    report["metric_noise"] = metric_noise(args.data, args.out, report["sequences"])
    table = format_pipeline_table(report)
    print(table)
    plot = plot_occlusion(report["occlusion"], args.out / "occlusion.png")
    path = args.json or args.out / "metrics.json"
    path.write_text(json.dumps(report, indent=1))
    (args.out / "report.md").write_text(f"# bench pipeline on {args.data}\n\n{table}\n\n"
                                        f"Error against occlusion: ![error against occlusion]({plot.name})\n")
    print(f"figures written to {path}, {args.out / 'report.md'} and {plot}")
    return 0


def _detector(args) -> int:
    from vistracker_ros.detection.benchmark import format_detector_table, run_detector_benchmark
    from vistracker_ros.detection.person import TRACKING_CONFIDENCE

    confidence = TRACKING_CONFIDENCE if args.tracking_confidence is None else args.tracking_confidence
    report = run_detector_benchmark(args.data, args.out, args.sequences, args.frames, args.real, args.prefit,
                                    tracking_confidence=confidence, facing=not args.no_facing,
                                    segmenter=not args.grabcut)
    print(format_detector_table(report))
    path = args.json or args.out / "detector_bench.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"figures written to {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"detector": _detector, "hvop": _hvop, "prefit": _prefit, "sifnet": _sifnet, "soak": _soak,
            "pipeline": _pipeline}[args.bench_command](args)


def _soak(args) -> int:
    from vistracker_ros.nodes.soak import run_soak

    report = run_soak(args.source, args.minutes, args.fps, args.frames, args.every, args.processes, args.set)
    s = report["summary"]
    print(f"published {report['published']} frames at {report['fps']:g}/s over {report['minutes']:g} min; "
          f"the run took in {s.get('frames_in')}, put out {s.get('frames_out')}; dropped {s.get('dropped')}; "
          f"lost {sum((s.get('lost') or {}).values())}; exit code {report['exit_code']}, "
          f"{report['stop_seconds']} s after SIGINT")
    print(f"RSS {report['rss_first_mb']} → {report['rss_last_mb']} MB ({report['rss_growth_mb_per_min']:+.2f} MB/min "
          f"after the first sample); latency p50 drift {report['latency_drift_ms_per_min']:+.1f} ms/min")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
        print(f"figures written to {args.json}")
    return 0 if report["exit_code"] == 0 else 1

