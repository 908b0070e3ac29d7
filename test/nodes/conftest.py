"""rclpy fixtures: each test gets its own context (the DDS domain is set in test/conftest.py)."""
from __future__ import annotations

import pytest


@pytest.fixture
def ros_context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _spin_until(executor, condition, timeout: float = 10.0) -> bool:
    """Spin until ``condition()`` holds or ``timeout`` seconds pass; returns whether it held."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        if condition():
            return True
    return condition()


@pytest.fixture
def spin_until():
    return _spin_until
