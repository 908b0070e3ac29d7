"""`vistracker prepare`: build the body-model caches once (Anny: 50-100 s cold, then instant)."""
from __future__ import annotations

import argparse
import time


def add_parser(sub) -> None:
    sub.add_parser("prepare", help="build the body-model caches (run once after installing)",
                   description=__doc__)


def run(args: argparse.Namespace) -> int:
    from vistracker_ros.body import create_body_model
    from vistracker_ros.config import body_model_config
    from vistracker_ros.objects import CATEGORIES, build_category

    # Anny always: the data engine's bodies are Anny's; the configured model too, if another.
    name, path = body_model_config()
    todo = [("anny", r, None) for r in ("full", "fitting", "fitting_body")] + ([(name, "full", path)]
                                                                             if name != "anny" else [])
    for body_model, resolution, model_path in todo:
        t = time.perf_counter()
        model = create_body_model(body_model, resolution, model_path)
        print(f"{body_model} {resolution}: {model.faces.shape[0]} faces, ready in {time.perf_counter() - t:.1f} s",
              flush=True)
    t = time.perf_counter()
    for name in CATEGORIES:
        build_category(name)
    print(f"{len(CATEGORIES)} object templates built in {time.perf_counter() - t:.1f} s")
    return 0
