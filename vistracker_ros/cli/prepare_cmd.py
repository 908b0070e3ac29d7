"""`vistracker prepare`: build the body-model caches once (Anny: 50-100 s cold, then instant)."""
from __future__ import annotations

import argparse
import time


def add_parser(sub) -> None:
    sub.add_parser("prepare", help="build the body-model caches (run once after installing)",
                   description=__doc__)


def run(args: argparse.Namespace) -> int:
    from vistracker_ros.body import create_body_model
    from vistracker_ros.objects import CATEGORIES, build_category

    for resolution in ("full", "fitting", "fitting_body"):
        t = time.perf_counter()
        model = create_body_model("anny", resolution)
        print(f"anny {resolution}: {model.faces.shape[0]} faces, ready in {time.perf_counter() - t:.1f} s", flush=True)
    t = time.perf_counter()
    for name in CATEGORIES:
        build_category(name)
    print(f"{len(CATEGORIES)} object templates built in {time.perf_counter() - t:.1f} s")
    return 0
