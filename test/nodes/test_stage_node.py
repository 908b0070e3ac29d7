"""What every node shares: a stage that raises is reported as ERROR and the node stays up;
parameters are checked at start; the command line's -p wins over the configuration."""
from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from vistracker_ros.nodes.graph import create_stage, node_parameters_under
from vistracker_ros.nodes.stage import ParameterError, StageNode
from vistracker_ros.runtime import Dropped


class _Echo:
    """An OnlineStage returning each frame at once; an input of 99 raises."""

    pending = 0

    def push(self, stamp_ns, x):
        if x == 99:
            raise ValueError("cannot take 99")
        return [(stamp_ns, Dropped("odd") if x % 2 else x)]

    def flush(self):
        return []


class _EchoNode(StageNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("echo", **kwargs)
        self.out = []
        self.run_stage(_Echo, lambda stamp, meta, x: self.out.append((stamp, x)), flush_after=0)


def test_a_stage_that_raises_reports_error_on_diagnostics_and_the_node_goes_on(ros_context, spin_until):
    node = _EchoNode(context=ros_context)
    heard: list[DiagnosticStatus] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: heard.extend(m.status), 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        for stamp, x in ((1, 2), (2, 99), (3, 4), (4, 5)):
            node.runner.submit(stamp, "cam", x)
        assert spin_until(executor, lambda: len(node.out) == 2 and node.runner.errors == 1)
        node.publish_diagnostics()
        assert spin_until(executor, lambda: any(s.level == DiagnosticStatus.ERROR for s in heard))
        error = next(s for s in heard if s.level == DiagnosticStatus.ERROR)
        assert "ValueError: cannot take 99" in error.message
        values = {kv.key: kv.value for kv in error.values}
        assert values["errors"] == "1" and values["dropped: stage error"] == "1" and values["dropped: odd"] == "1"
        assert node.out == [(1, 2), (3, 4)]
        node.publish_diagnostics()  # no new failure: the level recovers
        assert spin_until(executor, lambda: heard[-1].level != DiagnosticStatus.ERROR)
    finally:
        node.destroy_node()


def test_a_bad_window_setting_fails_at_start_naming_the_parameter(ros_context, anny_prefit):
    from vistracker_ros.nodes.prefit_node import PrefitNode

    with pytest.raises(ParameterError, match="node prefit: prefit stride 0 must lie in"):
        PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("stride", value=0)])
    with pytest.raises(ParameterError, match="parameter max_queue = 0"):
        PrefitNode(model=anny_prefit, context=ros_context, parameter_overrides=[Parameter("max_queue", value=0)])


def test_the_command_line_wins_over_the_configuration(anny_prefit):
    import rclpy
    from rclpy.context import Context

    ros_args = ["-p", "window:=24", "-p", "prefit:stride:=6"]
    params = node_parameters_under(ros_args, "prefit")
    assert "window" not in params and "stride" not in params and params["iterations"] == 60
    ctx = Context()
    rclpy.init(args=["vistracker", "--ros-args", *ros_args], context=ctx)
    try:
        node = create_stage("prefit", ctx, parameters=params)
        try:
            assert node.get_parameter("window").value == 24 and node.get_parameter("stride").value == 6
            assert node.get_parameter("iterations").value == 60  # from config/vistracker.yaml
            assert node.get_parameter("body_model").value == "anny"
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


class _CountingNode(StageNode):
    """Subscribes body/joint_states, as a downstream stage does."""

    def __init__(self, **kwargs) -> None:
        from sensor_msgs.msg import JointState

        super().__init__("counting", **kwargs)
        self.subscribe(JointState, "body/joint_states", lambda msg: None, frames=True)
        self.subscribe(JointState, "feedback", lambda msg: None)   # not one per frame


def _upstream_report(count: int, node: str = "/prefit"):
    from diagnostic_msgs.msg import KeyValue

    status = DiagnosticStatus(name="vistracker/prefit", hardware_id=node,
                              values=[KeyValue(key="published on /body/joint_states", value=str(count))])
    return DiagnosticArray(status=[status])


def _with_upstream(ros_context, **params):
    """A ``_CountingNode`` with ``params``, and a peer publishing body/joint_states and
    /diagnostics: (node, peer, its body publisher, its diagnostics publisher, the node's
    reports heard (DiagnosticStatus), an executor spinning both)."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from vistracker_ros.nodes.stage import RELIABLE

    node = _CountingNode(context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    peer = Node("upstream", context=ros_context)
    pub = peer.create_publisher(JointState, "body/joint_states", RELIABLE)
    diag = peer.create_publisher(DiagnosticArray, "/diagnostics", 10)
    heard: list[DiagnosticStatus] = []
    peer.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: heard.extend(s for s in m.status if s.hardware_id == "/counting"), 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    return node, peer, pub, diag, heard, executor


def test_messages_an_upstream_node_published_and_that_never_came_are_reported_lost(ros_context, spin_until):
    """The upstream reports 10 published, 6 arrive: after the grace period, 4 are lost on the topic;
    when the upstream stops reporting, it is named as silent."""
    from sensor_msgs.msg import JointState

    from vistracker_ros.nodes.stage import RELIABLE

    node, peer, pub, diag, heard, executor = _with_upstream(ros_context, loss_grace=0.3, silent_after=1.0,
                                                            diagnostics_period=0.2)
    feedback = peer.create_publisher(JointState, "feedback", RELIABLE)
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0 and len(heard) > 0)
        diag.publish(_upstream_report(0))  # the first report: counts start here
        spin_until(executor, lambda: False, timeout=0.3)
        for i in range(6):
            pub.publish(JointState())
        assert spin_until(executor, lambda: node.stats.received == 6)
        diag.publish(_upstream_report(10))
        values = lambda: {kv.key: kv.value for kv in heard[-1].values}  # noqa: E731
        assert spin_until(executor, lambda: values().get("lost on /body/joint_states") == "4", timeout=5.0)
        assert heard[-1].level == DiagnosticStatus.WARN and "4 messages lost on /body/joint_states" in heard[-1].message
        assert values()["received on /body/joint_states"] == "6"
        # No report from /prefit for silent_after seconds: named as silent.
        assert spin_until(executor, lambda: values().get("upstream silent") == "/prefit", timeout=5.0)
        # Once stopped, a node drops what still arrives, and counts it per frame.
        node.finish()
        pub.publish(JointState())
        assert spin_until(executor, lambda: node.stats.dropped["arrived after stop"] == 1)
        assert node.stats.frames_dropped == 1 and node.stats.received == 7
        # What is not a frame's own input (a fed-back pose) is counted on its topic, not as a frame.
        assert spin_until(executor, lambda: feedback.get_subscription_count() > 0)
        feedback.publish(JointState())
        assert spin_until(executor, lambda: values().get("received on /feedback") == "1", timeout=5.0)
        assert node.stats.frames_dropped == 1 and node.stats.dropped["arrived after stop"] == 1
    finally:
        node.destroy_node()
        peer.destroy_node()


def test_messages_that_arrive_before_the_upstreams_first_report_are_not_counted_lost(ros_context, spin_until):
    """The upstream's first report says 5 published, but 8 have arrived by the time it is heard
    (the data outran the report): once it reports 8, none is lost; 2 more published and not
    received are."""
    from sensor_msgs.msg import JointState

    node, peer, pub, diag, heard, executor = _with_upstream(ros_context, loss_grace=0.3, diagnostics_period=0.2)
    values = lambda: {kv.key: kv.value for kv in heard[-1].values}  # noqa: E731
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0 and len(heard) > 0)
        for _ in range(8):
            pub.publish(JointState())
        assert spin_until(executor, lambda: node.stats.received == 8)
        diag.publish(_upstream_report(5))
        spin_until(executor, lambda: False, timeout=0.4)
        diag.publish(_upstream_report(8))
        spin_until(executor, lambda: False, timeout=0.4)
        assert node.losses() == {"/body/joint_states": 0}
        diag.publish(_upstream_report(10))
        assert spin_until(executor, lambda: values().get("lost on /body/joint_states") == "2", timeout=5.0)
    finally:
        node.destroy_node()
        peer.destroy_node()
