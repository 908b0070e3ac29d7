"""`vistracker run`: the tracking graph on a live camera, a bag or a sequence folder.

Sources: ``topic:/camera/image_raw`` (a live camera; masks, keypoints and camera_info on
its sibling topics), ``camera:/camera/image_raw`` (a live camera that publishes images alone,
camera_info where it has one: the built-in detector makes the masks and keypoints),
``video:FILE`` (any video OpenCV reads, stamped from its frame rate, through the built-in
detector), ``bag:FILE`` (rosbag2, sqlite3 or MCAP, replayed with /clock) and ``behave:DIR``
(a BEHAVE-layout sequence). The detector tracks the object's mask from --object-box. All nodes share this process unless
--processes starts one per node. --out writes the results format (for `vistracker eval`),
--record the output topics to a bag (MCAP for a .mcap name, which Foxglove opens).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml


def _override(text: str) -> tuple[str, str, object]:
    node, dot, rest = text.partition(".")
    name, eq, value = rest.partition("=")
    if not dot or not eq:
        raise argparse.ArgumentTypeError(f"{text!r}: use NODE.PARAMETER=VALUE, e.g. prefit.window=32")
    return node, name, yaml.safe_load(value)


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the tracking graph on a camera, bag or sequence", description=__doc__)
    p.add_argument("--source", required=True,
                   help="behave:DIR, bag:FILE, video:FILE, topic:/camera/image_raw or camera:/camera/image_raw")
    p.add_argument("--out", type=Path, help="results file (or folder: results.json in it)")
    p.add_argument("--record", type=Path, help="write the output topics to this bag (.mcap: MCAP)")
    p.add_argument("--processes", action="store_true", help="one process per node instead of one for all")
    p.add_argument("--rate", type=float, default=0.0,
                   help="replay speed relative to the frame stamps (1: real time; 0, the default: as fast as the "
                        "graph takes frames)")
    p.add_argument("--frames", type=int, help="only the first N frames of a replay")
    p.add_argument("--namespace", default="", help="namespace for the whole graph")
    p.add_argument("--object", default="", metavar="CATEGORY|MESH",
                   help="the object's template (a category or a mesh file) for a bag or a live camera; a sequence "
                        "folder names its own")
    p.add_argument("--object-box", default="", metavar="X,Y,W,H",
                   help="video: and camera: sources: the object's box in the first frame (pixels), from which its "
                        "mask is tracked (a sensor_msgs/RegionOfInterest on camera/object_roi restarts it)")
    p.add_argument("--fov", type=float, default=0.0, metavar="DEG",
                   help="the camera's horizontal field of view where it publishes no camera_info (default: the "
                        "Kinect k1's, 96°, as the generated sequences; a phone or webcam is nearer 65°)")
    p.add_argument("--restart", type=int, default=0, metavar="N",
                   help="with --processes: start a node whose process died again, up to N times (default 0: a dead "
                        "node stops the run, which exits with code 1)")
    p.add_argument("--set", type=_override, action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override a node parameter of config/vistracker.yaml (repeatable)")
    p.add_argument("--summary", type=Path, help="also write the run's throughput and latency as JSON")
    p.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                   help="a replay first waits (up to 30 s) for N nodes outside the graph to subscribe to its outputs, "
                        "so that they see every frame")
    p.add_argument("--start-delay", type=float, default=0.0, metavar="S",
                   help="a replay waits S seconds before its first frame (for subscribers it cannot count)")


def run(args: argparse.Namespace) -> int:
    from vistracker_ros.nodes.graph import run_graph

    overrides: dict[str, dict] = {}
    for node, name, value in args.set:
        overrides.setdefault(node, {})[name] = value
    summary = run_graph(args.source, out=args.out, record=args.record, processes=args.processes, rate=args.rate,
                        namespace=args.namespace, frames=args.frames, parameters=overrides,
                        subscribers=args.wait_subscribers, start_delay=args.start_delay, restart=args.restart,
                        object_spec=args.object, object_box=args.object_box, fov_deg=args.fov)
    print(summary.text())
    if args.summary:
        args.summary.write_text(json.dumps(summary.to_dict(), indent=1))
    return 0 if (summary.frames_out or not summary.frames_in) and not summary.dead else 1
