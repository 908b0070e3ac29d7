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
