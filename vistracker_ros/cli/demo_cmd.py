"""`vistracker demo`: the main job end to end, on a generated sequence or on your own video.

Without --video it generates a short interaction sequence with the data engine (BEHAVE
layout, rendered at 640x480), replays it through the runtime graph (`vistracker run`:
ingest, SMPL-T prefit, SIF-Net, HVOP-Net, the joint optimisation, markers), scores the
tracked body and object with the paper's protocol next to a copy of the ground truth
corrupted with known noise and depth drift, and draws the tracked body and object over a
frame. With --video FILE it tracks your clip through the graph with the built-in detector
(give the object's box in the first frame with --object-box X,Y,W,H and its category or mesh
with --object) and writes results.json and overlay.png, a strip of frames with the tracked
body and object drawn over them.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from vistracker_ros.data.programs import PROGRAMS, programs_for
from vistracker_ros.objects import CATEGORIES, build_category

if TYPE_CHECKING:
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.results import Results

# The body model, the data engine, the evaluation and the renderer are imported where used:
# every `vistracker` command (each node's process too) imports this module, and importing them
# here made `vistracker --help` take 6 s.


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on a small sequence", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("vistracker_demo"), help="output folder")
    p.add_argument("--object", default="boxmedium", metavar="CATEGORY",
                   help=f"object category ({', '.join(CATEGORIES)}); with --video also a mesh file")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--program", choices=sorted(PROGRAMS), help="interaction program (default: hold_and_turn where the "
                   "object suits it: held from the first frame, where the others spend seconds walking up to it)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", type=Path, help="track this video file instead (any file OpenCV reads)")
    p.add_argument("--object-box", default="", metavar="X,Y,W,H",
                   help="with --video: the object's box in the first frame (pixels)")
    p.add_argument("--fov", type=float, default=0.0, metavar="DEG",
                   help="with --video: the camera's horizontal field of view (default: the Kinect k1's, 96°)")


def corrupt(gt: Results, seed: int, noise_m: float = 0.02, drift_m_per_s: float = 0.10,
            rot_noise_deg: float = 5.0) -> Results:
    """A copy with Gaussian translation noise, a depth drift and object rotation noise."""
    from scipy.spatial.transform import Rotation

    from vistracker_ros.results import FrameResult, Results

    rng = np.random.default_rng(seed)
    out = Results(body_model=gt.body_model, object_category=gt.object_category,
                  object_template=gt.object_template, fps=gt.fps)
    for f in gt.frames:
        shift = rng.normal(0, noise_m, 3) + np.array([0.0, 0.0, drift_m_per_s * f.stamp])
        body = dict(f.body, transl=f.body["transl"] + shift)
        dr = Rotation.from_rotvec(np.radians(rot_noise_deg) * rng.normal(0, 1, 3) / np.sqrt(3))
        out.frames.append(FrameResult(
            name=f.name, stamp_ns=f.stamp_ns, body=body,
            object_rotation=(dr * Rotation.from_matrix(f.object_rotation)).as_matrix(),
            object_translation=f.object_translation + shift, object_visibility=f.object_visibility,
        ))
    return out


def _overlay(seq: BehaveSequence, results: Results, model, template, index: int, gt: Results) -> np.ndarray:
    from vistracker_ros.body import BodyParams
    from vistracker_ros.visualization import MeshLayer, draw_meshes

    frame = seq.frame(index)
    f = results.frames[index]
    params = BodyParams.from_numpy({k: v[None] for k, v in f.body.items()})
    verts = model(params).vertices[0].detach().numpy()
    obj = f if f.object_rotation is not None else gt.frames[index]
    layers = [
        MeshLayer(verts, model.faces.numpy(), (200, 170, 140)),
        MeshLayer(template.posed(obj.object_rotation, obj.object_translation), template.faces, (40, 120, 230)),
    ]
    return draw_meshes(frame.image[..., ::-1].copy(), layers, seq.intrinsics)


def _video_frames_at(path: Path, indices: list[int]) -> dict[int, np.ndarray]:
    """BGR frames of a video at the given indices."""
    cap, out, index = cv2.VideoCapture(str(path)), {}, 0
    wanted = set(indices)
    while wanted - set(out):
        ok, bgr = cap.read()
        if not ok:
            break
        if index in wanted:
            out[index] = bgr
        index += 1
    cap.release()
    return out


def _video_demo(args: argparse.Namespace) -> int:
    from vistracker_ros.body import BodyParams, create_body_model
    from vistracker_ros.geometry import KINECT_K1, CameraIntrinsics
    from vistracker_ros.nodes.graph import run_graph
    from vistracker_ros.objects import load_template
    from vistracker_ros.results import load_results
    from vistracker_ros.visualization import MeshLayer, draw_meshes

    args.out.mkdir(parents=True, exist_ok=True)
    print(f"tracking {args.video} through the runtime graph with the built-in detector ...")
    summary = run_graph(f"video:{args.video}", out=args.out / "results.json", log=lambda *_: None,
                        object_spec=args.object, object_box=args.object_box, fov_deg=args.fov)
    print(summary.text() + "\n")
    results = load_results(args.out / "results.json")
    (args.out / "metrics.json").write_text(json.dumps({"runtime": summary.to_dict()}, indent=1))
    fps = cv2.VideoCapture(str(args.video)).get(cv2.CAP_PROP_FPS)
    valid = [f for f in results.frames if f.valid]
    if not valid:
        print(f"no frame of {args.video} had a person the detector found: no overlay")
        return 1
    picked = [valid[int(i)] for i in np.linspace(0, len(valid) - 1, min(6, len(valid)))]
    frames = _video_frames_at(args.video, [int(round(f.stamp_ns * 1e-9 * fps)) for f in picked])
    model = create_body_model(results.body_model, "full")
    template = load_template(args.object) if args.object else None
    tiles = []
    for f in picked:
        bgr = frames.get(int(round(f.stamp_ns * 1e-9 * fps)))
        if bgr is None:
            continue
        h, w = bgr.shape[:2]
        k = CameraIntrinsics.from_fov(args.fov, w, h) if args.fov > 0 else KINECT_K1.scaled(w, h)
        verts = model(BodyParams.from_numpy({key: v[None] for key, v in f.body.items()})).vertices[0].detach().numpy()
        layers = [MeshLayer(verts, model.faces.numpy(), (200, 170, 140))]
        if template is not None and f.object_rotation is not None:
            layers.append(MeshLayer(template.posed(f.object_rotation, f.object_translation), template.faces,
                                    (40, 120, 230)))
        tiles.append(draw_meshes(bgr, layers, k))
    rows = [np.concatenate(tiles[i:i + 3] + [np.zeros_like(tiles[0])] * (3 - len(tiles[i:i + 3])), axis=1)
            for i in range(0, len(tiles), 3)]
    cv2.imwrite(str(args.out / "overlay.png"), np.concatenate(rows, axis=0))
    print(f"wrote {args.out}/results.json, metrics.json and overlay.png ({len(tiles)} frames with the tracked body"
          + (" and object)" if template is not None else "; give --object to draw the object too)"))
    return 0


def run(args: argparse.Namespace) -> int:
    if args.video is not None:
        return _video_demo(args)
    from vistracker_ros.data.behave import BehaveSequence
    from vistracker_ros.data.engine import Engine
    from vistracker_ros.data.scene import sample_scene, split_pool
    from vistracker_ros.evaluation import evaluate, format_table
    from vistracker_ros.nodes.graph import run_graph
    from vistracker_ros.results import load_results, save_results

    if args.object not in CATEGORIES:
        print(f"vistracker demo: error: --object {args.object!r} is not a category the data engine generates "
              f"({', '.join(CATEGORIES)})", file=sys.stderr)
        return 2
    suited = programs_for(args.object)
    program = args.program or ("hold_and_turn" if "hold_and_turn" in suited else suited[0])
    if program not in suited:
        print(f"vistracker demo: error: --program {program} does not suit a {args.object}; these do: "
              f"{', '.join(suited)}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    engine = Engine(640, 480)
    spec = sample_scene(args.seed, "synth", program, args.object, split_pool("synth", args.seed))
    print(f"generating a {args.frames}-frame '{spec.program}' sequence with a {args.object} ...")
    engine.generate(spec, args.out / "sequence", args.frames)
    engine.close()
    seq = BehaveSequence(args.out / "sequence")
    gt = seq.ground_truth()
    template = build_category(args.object)
    noisy = corrupt(gt, seed=args.seed + 1)
    save_results(gt, args.out / "gt.json")
    save_results(noisy, args.out / "corrupted.json")
    window = min(32, max(4, args.frames // 2))
    print(f"tracking it through the runtime graph (prefit window {window}, stride {window // 4}) ...")
    summary = run_graph(f"behave:{args.out / 'sequence'}", out=args.out / "results.json", log=lambda *_: None,
                        parameters={"prefit": {"window": window, "stride": max(1, window // 4), "flush_after": 0.5}})
    print(summary.text() + "\n")
    tracked = load_results(args.out / "results.json")
    metrics = {"runtime": summary.to_dict()}
    model = engine.full  # close() released only the renderer
    for label, pred in (("tracked", tracked), ("corrupted", noisy)):
        report = evaluate(pred, gt, window_seconds=10.0, body_model=model)
        print(format_table(report, method={"tracked": "tracked (SMPL-T)", "corrupted": "ground truth + 2 cm noise, "
                                           "10 cm/s drift, 5 deg"}[label]) + "\n")
        metrics[label] = report.metrics
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    mid = len(gt.frames) // 2
    panel = np.concatenate([_overlay(seq, tracked, model, template, mid, gt),
                            _overlay(seq, gt, model, template, mid, gt)], axis=1)
    cv2.imwrite(str(args.out / "overlay.png"), panel)
    print(f"wrote {args.out}/sequence (BEHAVE layout), results.json (tracked), gt.json, corrupted.json, "
          "metrics.json and overlay.png (left: tracked body, right: ground truth)")
    return 0

