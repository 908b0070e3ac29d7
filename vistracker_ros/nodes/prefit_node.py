"""The SMPL-T prefit node: the windowed fit of Eq. 1 on the stream of checked frames.

Subscribes ``frame/keypoints`` and ``frame/camera_info`` (the ingest node's outputs, one
stamp per frame). Publishes, per frame and with its stamp and frame_id, ``window`` frames
after it arrived (or ``flush_after`` seconds after the input stops):
  ``body/joint_states``  sensor_msgs/JointState, the body encoding of ``messages``
  ``body/pose``          geometry_msgs/PoseStamped, the root joint in the camera frame
The fit runs on a worker thread behind a bounded queue, so the subscriptions never block;
when frames come faster than it fits, the queue drops by ``drop_policy`` and counts it.
"""
from __future__ import annotations

import threading
import time

import torch
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, JointState

from vistracker_ros.body import MAIN_JOINTS
from vistracker_ros.nodes.messages import (MessageError, body_root_to_msg, body_to_msg, camera_info_from_msg,
                                           keypoints_from_msg, stamp_ns)
from vistracker_ros.nodes.stage import ParameterError, StageNode
from vistracker_ros.runtime import ApproximateSync, BoundedQueue, Group

__all__ = ["PrefitNode"]


class PrefitNode(StageNode):
    def __init__(self, model=None, **kwargs) -> None:
        super().__init__("prefit", **kwargs)
        from vistracker_ros.body import create_body_model
        from vistracker_ros.prefit import PosePrior, PrefitConfig
        from vistracker_ros.prefit.lifter import load_lifter
        from vistracker_ros.prefit.windowed import ITERATIONS, STRIDE, WINDOW

        self.window = self.param("window", WINDOW, "frames per window of the fit")
        self.stride = self.param("stride", STRIDE, "new frames per window update")
        self.iterations = self.param("iterations", ITERATIONS, "loss evaluations (L-BFGS) per window update")
        self.max_update_seconds = self.param("max_update_seconds", 0.45,
                                             "stop an update's fit at this time (0: its evaluations alone bound it)")
        if self.max_update_seconds < 0:
            raise ParameterError(f"node {self.get_name()}: parameter max_update_seconds = {self.max_update_seconds} is "
                                 "negative (0 turns the bound off)")
        self.flush_after = self.param("flush_after", 1.0, "seconds without input after which pending frames go out")
        policy = self.param("drop_policy", "drop_oldest", "when the queue is full: drop_oldest or drop_newest")
        max_queue = self.param("max_queue", 256, "frames waiting for the fit before drops start")
        threads = self.param("threads", 0, "torch threads for the fit (0: torch's default)")
        if threads > 0:
            torch.set_num_threads(threads)
        self.model = model or create_body_model("anny", "fitting_body")
        # The floor plane is fitted in the camera frame over the stream: a moving camera's floor moves.
        floor = self.param("floor", True, "pull the feet to the floor plane seen so far (false for a moving camera)")
        self.prior, self.lifter = PosePrior.load(), load_lifter()
        self.cfg = PrefitConfig() if floor else PrefitConfig(w_ground=0.0)
        self.sync = ApproximateSync(["keypoints", "camera_info"], 0, 10,
                                    on_drop=lambda name, stamp, reason: self.reject(f"frame/{name}", stamp, reason))
        self.queue: BoundedQueue[tuple] = BoundedQueue(
            max_queue, policy, on_drop=lambda item: self.reject("frame/keypoints", item[0], f"queue full ({policy})"))
        self.lock = threading.Lock()
        self.windower = None
        self.pending: list[tuple[int, str, float]] = []  # (stamp, frame_id, arrival) of frames in the windower
        self._last_input = self.now_s()
        self._stop = threading.Event()
        self.create_subscription(JointState, "frame/keypoints", lambda m: self._on("keypoints", m), self.input_qos)
        self.create_subscription(CameraInfo, "frame/camera_info", lambda m: self._on("camera_info", m),
                                 self.input_qos)
        self.pub_joints = self.create_publisher(JointState, "body/joint_states", self.output_qos)
        self.pub_root = self.create_publisher(PoseStamped, "body/pose", self.output_qos)
        self.required_inputs, self.required_outputs = ["frame/keypoints", "frame/camera_info"], ["body/joint_states"]
        self.worker = threading.Thread(target=self._work, name="prefit", daemon=True)
        self.worker.start()

    def queue_depth(self) -> int:
        with self.lock:
            return len(self.queue) + len(self.pending)

    def _on(self, name: str, msg) -> None:
        stamp = stamp_ns(msg.header)
        if name == "keypoints":
            self.stats.received += 1
        try:
            item = keypoints_from_msg(msg) if name == "keypoints" else camera_info_from_msg(msg)
        except MessageError as exc:
            self.reject(f"frame/{name}", stamp, str(exc))
            return
        for group in self.sync.add(name, stamp, (item, msg.header.frame_id)):
            self._enqueue(group)

    def _enqueue(self, group: Group) -> None:
        ((kp, layout), frame_id), (k, _) = group.items["keypoints"], group.items["camera_info"]
        if layout != self.cfg.layout:
            self.reject("frame/keypoints", group.stamp_ns, f"keypoints in layout {layout}; this fit expects "
                                                           f"{self.cfg.layout}")
            return
        with self.lock:
            self.queue.put((group.stamp_ns, frame_id, self.now_s(), kp, k))
            self._last_input = self.now_s()

    def _work(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                item = self.queue.get()
                idle = self.now_s() - self._last_input > self.flush_after
            if item is not None:
                self._push(item)
            elif idle and self.pending:
                self.flush()
            else:
                time.sleep(0.01)

    def _push(self, item) -> None:
        from vistracker_ros.prefit import PrefitWindower
        from vistracker_ros.prefit.fit import person_in_view

        stamp, frame_id, arrival, kp, k = item
        if self.windower is not None and self.windower.k != k:
            self.get_logger().warning("camera intrinsics changed: the fit starts over")
            self.flush()
        if self.windower is None:
            self.windower = PrefitWindower(self.model, k, self.prior, self.cfg, self.lifter, self.window,
                                           self.stride, self.iterations, self.max_update_seconds or None)
        self.pending.append((stamp, frame_id, arrival, bool(person_in_view(kp[None], self.cfg)[0])))
        self._publish(self.windower.push(kp))

    def flush(self) -> None:
        """Fit and publish every frame still in the window (the stream paused or ended)."""
        if self.windower is not None:
            self._publish(self.windower.flush())
            self.windower = None

    def _publish(self, frames) -> None:
        for _, params in frames:
            stamp, frame_id, arrival, seen = self.pending.pop(0)
            if not seen:  # fitted for the frames around it, but a guess: no body goes out
                self.stats.drop("no person in view")
                continue
            body = {k: v[0] for k, v in params.numpy().items()}
            self.pub_joints.publish(body_to_msg(body, MAIN_JOINTS, stamp, frame_id))
            self.pub_root.publish(body_root_to_msg(body, stamp, frame_id))
            self.stats.processed += 1
            self.stats.latencies.append(self.now_s() - arrival)

    def finish(self, timeout: float = 600.0) -> None:
        """Process everything queued, then flush (end of stream), from the caller's thread."""
        end = self.now_s() + timeout
        while self.now_s() < end:
            with self.lock:
                busy = len(self.queue) > 0
            if not busy:
                break
            time.sleep(0.01)
        self._stop.set()
        self.worker.join()
        self.flush()

    def destroy_node(self) -> None:
        self._stop.set()
        if self.worker.is_alive():
            self.worker.join()
        super().destroy_node()
