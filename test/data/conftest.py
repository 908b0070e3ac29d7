"""A short generated sequence, written once per session at a small image size."""
from __future__ import annotations

import pytest

from vistracker_ros.data.engine import Engine
from vistracker_ros.data.scene import sample_scene, split_pool


@pytest.fixture(scope="session")
def engine():
    e = Engine(320, 240)
    yield e
    e.close()


@pytest.fixture(scope="session")
def small_spec():
    return sample_scene(5, "test", "lift_and_carry", "boxmedium", split_pool("test", 0))


@pytest.fixture(scope="session")
def generated(engine, small_spec, tmp_path_factory):
    """(folder, stats) of a 16-frame lift-and-carry sequence at 320×240."""
    out = tmp_path_factory.mktemp("seq") / "boxmedium"
    stats = engine.generate(small_spec, out, frames=16)
    return out, stats
