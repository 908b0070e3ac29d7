"""Shared fixtures: body models are built once per session (Anny loads from its cache)."""
from __future__ import annotations

import pytest

from vistracker_ros.body import create_body_model
from vistracker_ros.data import scripted_carry
from vistracker_ros.objects import build_category


@pytest.fixture(scope="session")
def anny_full():
    return create_body_model("anny", "full")


@pytest.fixture(scope="session")
def anny_fitting():
    return create_body_model("anny", "fitting")


@pytest.fixture(scope="session")
def short_sequence(anny_full):
    """A 12-frame scripted ground truth at 30 fps with a basketball."""
    return scripted_carry(anny_full, build_category("basketball"), frames=12, fps=30.0, seed=3)
