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


class Peer:
    """A node beside the one under test: publishes its inputs, hears one output and /diagnostics."""

    def __init__(self, ros_context, node, inputs: dict, output: tuple) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from vistracker_ros.nodes.stage import RELIABLE

        self.node = Node("peer", context=ros_context)
        self.pubs = {key: self.node.create_publisher(cls, topic, RELIABLE) for key, (cls, topic) in inputs.items()}
        self.got, self.diags = [], []
        self.node.create_subscription(output[0], output[1], self.got.append, RELIABLE)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 10)
        self.executor = SingleThreadedExecutor(context=ros_context)
        self.executor.add_node(node)
        self.executor.add_node(self.node)

    def connected(self) -> bool:
        return all(p.get_subscription_count() for p in self.pubs.values())

    def latest(self) -> dict[str, str]:
        """The last /diagnostics values heard ({} before any)."""
        return {kv.key: kv.value for kv in self.diags[-1].status[0].values} if self.diags else {}


@pytest.fixture
def peer(ros_context):
    """``peer(node, inputs={key: (cls, topic)}, output=(cls, topic))`` → a Peer; destroyed after the test."""
    made = []

    def make(node, inputs: dict, output: tuple) -> Peer:
        made.append(Peer(ros_context, node, inputs, output))
        return made[-1]

    yield make
    for p in made:
        p.node.destroy_node()
