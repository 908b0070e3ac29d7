"""`vistracker demo`: the main job end to end on a small sequence.

It generates a short interaction sequence with the data engine (BEHAVE layout,
rendered at 640x480), replays it through the runtime graph (`vistracker run`: ingest,
SMPL-T prefit over sliding windows, markers), scores the tracked bodies with the paper's
protocol next to a copy of the ground truth corrupted with known noise and depth drift,
and draws the tracked body over a frame. The object is not tracked yet (SIF-Net and the
joint optimisation are still being built): the overlay shows its ground-truth pose.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vistracker_ros.body import BodyParams
from vistracker_ros.data.behave import BehaveSequence
from vistracker_ros.data.engine import Engine
from vistracker_ros.data.programs import PROGRAMS, programs_for
from vistracker_ros.data.scene import sample_scene, split_pool
from vistracker_ros.evaluation import evaluate, format_table
from vistracker_ros.objects import CATEGORIES, build_category
from vistracker_ros.results import FrameResult, Results, load_results, save_results
from vistracker_ros.visualization import MeshLayer, draw_meshes


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on a small sequence", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("vistracker_demo"), help="output folder")
    p.add_argument("--object", default="boxmedium", choices=CATEGORIES, help="object category")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--program", choices=sorted(PROGRAMS), help="interaction program (default: hold_and_turn where the "
                   "object suits it: held from the first frame, where the others spend seconds walking up to it)")
    p.add_argument("--seed", type=int, default=0)


def corrupt(gt: Results, seed: int, noise_m: float = 0.02, drift_m_per_s: float = 0.10,
            rot_noise_deg: float = 5.0) -> Results:
    """A copy with Gaussian translation noise, a depth drift and object rotation noise."""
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


def run(args: argparse.Namespace) -> int:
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
    from vistracker_ros.nodes.graph import run_graph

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

