"""What every vistracker node shares: declared parameters, /diagnostics, bad-input reporting,
and the worker that runs its method stage (``runtime.StageRunner``)."""
from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from vistracker_ros.errors import VistrackerError
from vistracker_ros.runtime import StageRunner, StageStats

__all__ = ["RELIABLE", "ParameterError", "StageNode"]

# What the graph's own listeners (recorders, tests) subscribe with: every output, in order.
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class ParameterError(VistrackerError, ValueError):
    """A node parameter of the wrong type; the text names the node and the parameter."""


class StageNode(Node):
    """A node for one pipeline stage. Subclasses declare their parameters through ``param``."""

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.stats = StageStats(name)
        self.diagnostics_period = self.param("diagnostics_period", 1.0, "seconds between /diagnostics reports")
        reliable = self.param("reliable_input", False, "reliable instead of best-effort input QoS")
        self.input_qos = (QoSProfile(depth=self.param("input_depth", 10, "input queue depth"),
                                     reliability=ReliabilityPolicy.RELIABLE) if reliable else qos_profile_sensor_data)
        # Reliable outputs with room for a whole window published at once (a prefit flush).
        self.output_qos = QoSProfile(depth=self.param("output_depth", 100, "output queue depth"),
                                     reliability=ReliabilityPolicy.RELIABLE)
        # Topics that must be linked before frames can flow (see connected()).
        self.required_inputs: list[str] = []
        self.required_outputs: list[str] = []
        self.runner: StageRunner | None = None
        self._reported_errors = 0
        # Diagnostics go to the absolute topic: one aggregator for the whole graph.
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(self.diagnostics_period, self.publish_diagnostics)

    def param(self, name: str, default: Any, description: str) -> Any:
        """Declares a parameter; an integer given for a float one is taken as that float."""
        value = self.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                                          dynamic_typing=True)).value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not type(default):
            raise ParameterError(f"node {self.get_name()}: parameter {name} = {value!r} is not a "
                                 f"{type(default).__name__} ({description})")
        return value

    def body_model_choice(self) -> tuple[str, str | None]:
        """(name, model file) of the configured body model: ``body.model`` / ``body.model_path`` of
        the configuration, which the graph passes as these two parameters."""
        name = self.param("body_model", "anny", "body model: anny or smpl (config: body.model)")
        path = self.param("body_model_path", "", "the SMPL model file for body_model smpl (config: body.model_path)")
        if name not in ("anny", "smpl"):
            raise ParameterError(f"node {self.get_name()}: parameter body_model = {name!r}: use anny or smpl")
        return name, path or None

    def run_stage(self, make_stage, emit, *, flush_after: float, max_queue: int = 256,
                  policy: str = "drop_oldest") -> StageRunner:
        """Runs the node's ``OnlineStage`` on a worker behind a bounded queue; ``emit(stamp, frame_id,
        output)`` publishes. The first stage is made here, so that the stage's own checks of its
        settings fail the node at start, naming it. A stage that raises later is reported as
        ERROR on /diagnostics and in the log, loses the frames it held (counted as "stage
        error") and starts afresh."""
        try:
            first = make_stage()
        except ValueError as exc:
            raise ParameterError(f"node {self.get_name()}: {exc}") from exc
        try:
            self.runner = StageRunner(make_stage, emit, self.stats, max_queue, policy, flush_after,
                                      on_error=lambda text: self.get_logger().error(f"stage failed: {text}"),
                                      name=self.get_name(), stage=first)
        except ValueError as exc:  # the queue's own checks
            raise ParameterError(f"node {self.get_name()}: parameter max_queue = {max_queue} / drop_policy = "
                                 f"{policy!r}: {exc}") from exc
        return self.runner

    def queue_depth(self) -> int:
        return self.runner.pending if self.runner is not None else 0

    def finish(self) -> None:
        """End of stream: process what is queued and publish what the stage still holds."""
        if self.runner is not None:
            self.runner.finish()

    def destroy_node(self) -> None:
        if self.runner is not None:
            self.runner.close()
        super().destroy_node()

    def connected(self) -> bool:
        """Whether this node's participant has discovered a publisher for every required input
        and a subscriber for every required output (a replay waits for it, or loses its first frames)."""
        return (all(self.count_publishers(self.resolve_topic_name(t)) > 0 for t in self.required_inputs)
                and all(self.count_subscribers(self.resolve_topic_name(t)) > 0 for t in self.required_outputs))

    def reject(self, topic: str, stamp_ns: int | None, reason: str) -> None:
        """A bad or unusable input: counted, logged, and the node goes on."""
        self.stats.drop(reason)
        when = "" if stamp_ns is None else f" at stamp {stamp_ns * 1e-9:.6f}"
        self.get_logger().warning(f"dropped a message on {self.resolve_topic_name(topic)}{when}: {reason}")

    def publish_diagnostics(self) -> None:
        new_drops = self.stats.new_drops()
        level = DiagnosticStatus.WARN if new_drops else DiagnosticStatus.OK
        message = f"{new_drops} frames dropped since the last report" if new_drops else "ok"
        errors = self.runner.errors if self.runner is not None else 0
        if errors > self._reported_errors:  # ERROR until a report with no new failure
            level, message = DiagnosticStatus.ERROR, f"stage failed ({errors} in all): {self.runner.last_error}"
        self._reported_errors = errors
        values = [KeyValue(key=k, value=v) for k, v in self.stats.values(self.queue_depth()).items()]
        values.append(KeyValue(key="connected", value=str(self.connected()).lower()))
        values.append(KeyValue(key="errors", value=str(errors)))
        status = DiagnosticStatus(level=level, name=f"vistracker/{self.get_name()}", message=message,
                                  hardware_id=self.get_fully_qualified_name(), values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    @staticmethod
    def now_s() -> float:
        return time.perf_counter()
