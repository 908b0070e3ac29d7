"""The one contract of an online stage, and the worker that runs one behind a bounded queue.

Every method stage that runs on a stream (the windowed prefit, HVOP-Net's sliding infill,
and the stages to come) is an ``OnlineStage``: ``push`` one frame's inputs with the frame's
stamp and get back what is ready, ``flush`` at the end of the stream (or a pause) for all it
still holds. An output is paired with the stamp of the frame it belongs to, so whoever
publishes it keeps the image's stamp. ``Dropped(reason)`` in place of an output says the
frame was seen but yields nothing (no person in view, no object visible).

``StageRunner`` is what a node runs a stage with, ROS-free so it is tested without a graph:
a worker thread, a bounded queue with a drop policy, the drop accounting, the flush after
an idle time, and a stage that raises is reported (``errors``, ``last_error``) and started
afresh on the next frame instead of taking the worker down.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Generic, Protocol, TypeVar

from vistracker_ros.runtime.frames import BoundedQueue
from vistracker_ros.runtime.stats import StageStats

__all__ = ["AFTER_STOP", "Dropped", "OnlineStage", "StageRunner"]

AFTER_STOP = "arrived after stop"

I = TypeVar("I", contravariant=True)
O = TypeVar("O")


@dataclass(frozen=True)
class Dropped:
    """The output of a frame that yields nothing; ``reason`` is one of the stage's fixed reasons."""

    reason: str


class OnlineStage(Protocol[I, O]):
    """A method stage on a stream of frames, in stamp order."""

    @property
    def pending(self) -> int:
        """Frames pushed and not yet returned."""

    def push(self, stamp_ns: int, inputs: I) -> list[tuple[int, O | Dropped]]:
        """One frame's inputs → the (stamp, output) pairs that are ready, in stamp order."""

    def flush(self) -> list[tuple[int, O | Dropped]]:
        """Everything still held, in stamp order; the stage then starts a new stream."""


class StageRunner(Generic[I, O]):
    """Runs ``make_stage()`` on a worker thread; ``emit(stamp_ns, meta, output)`` publishes.

    ``meta`` travels with a frame from ``submit`` to ``emit`` (a frame_id, say). ``stats``
    counts processed (emitted), dropped (by reason) and latency (seconds from submit to
    emit); what was received is the node's to count, as messages arrive. ``flush_after``:
    seconds without input after which the stage flushes what it holds (a paused stream); 0
    or less: only ``finish`` flushes. ``stage``: one already made (by a node checking its
    parameters), used until it fails.
    """

    def __init__(self, make_stage: Callable[[], OnlineStage[I, O]], emit: Callable[[int, Any, O], None],
                 stats: StageStats, max_queue: int = 256, policy: str = "drop_oldest", flush_after: float = 1.0,
                 on_error: Callable[[str], None] | None = None, name: str = "stage",
                 stage: OnlineStage[I, O] | None = None) -> None:
        self.make_stage, self.emit, self.stats, self.flush_after = make_stage, emit, stats, flush_after
        self.on_error = on_error
        self.queue: BoundedQueue[tuple[int, Any]] = BoundedQueue(  # (stamp, inputs)
            max_queue, policy, on_drop=lambda item: self._lose(item[0], f"queue full ({policy})"))
        self.stage = stage
        self.errors, self.last_error = 0, ""
        self._meta: dict[int, tuple[Any, float]] = {}  # stamp → (meta, submitted at) of frames in flight
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)   # a frame queued, or the stop
        self._last_input = time.perf_counter()
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name=name, daemon=True)
        self._worker.start()

    @property
    def pending(self) -> int:
        """Frames queued or held by the stage."""
        with self._lock:
            return len(self._meta)

    def submit(self, stamp_ns: int, meta: Any, inputs: I) -> None:
        """One frame's inputs (thread-safe); the queue's policy drops a frame when it is full, and a
        frame that comes once ``finish`` has begun is dropped as ``AFTER_STOP``."""
        if self._stop.is_set():
            self.stats.drop(AFTER_STOP, stamp_ns)
            return
        with self._lock:
            self._meta[stamp_ns] = (meta, time.perf_counter())
            self.queue.put((stamp_ns, inputs))
            self._last_input = time.perf_counter()
            self._wake.notify()

    def _lose(self, stamp_ns: int, reason: str) -> None:
        self._meta.pop(stamp_ns, None)
        self.stats.drop(reason, stamp_ns)

    def _work(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                item = self.queue.get()
                if item is None:
                    until_flush = self._until_flush()
                    if until_flush is None or until_flush > 0:
                        # Asleep until a frame or the stop comes, or the idle flush is due: a
                        # worker that polled would take the GIL from the stages that compute.
                        self._wake.wait(until_flush)
                        continue
            if item is not None:
                self._call(lambda: self._stage().push(*item))
            else:
                self._call(self.stage.flush)

    def _until_flush(self) -> float | None:
        """Seconds until the frames the stage holds are flushed for want of input (≤ 0: now);
        None when it holds none or ``flush_after`` is off. Called with the lock held."""
        if self.flush_after <= 0 or self.stage is None or not self.stage.pending:
            return None
        return self.flush_after - (time.perf_counter() - self._last_input)

    def _stage(self) -> OnlineStage[I, O]:
        if self.stage is None:
            self.stage = self.make_stage()
        return self.stage

    def _call(self, step: Callable[[], list]) -> None:
        """One push or flush; a stage that raises loses what it held (counted) and starts afresh."""
        t0 = time.perf_counter()
        try:
            outputs = step()
        except Exception as exc:  # noqa: BLE001 - any failure of a stage must leave the node running
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            with self._lock:
                queued = {stamp for stamp, _ in self.queue}
                for stamp in [s for s in self._meta if s not in queued]:
                    self._lose(stamp, "stage error")
            self.stage = None
            if self.on_error is not None:
                self.on_error(f"{self.last_error}\n{traceback.format_exc()}")
            return
        finally:
            self.stats.busy_seconds += time.perf_counter() - t0
        for stamp, out in outputs:
            with self._lock:
                meta, submitted = self._meta.pop(stamp, (None, None))
            if isinstance(out, Dropped):
                self.stats.drop(out.reason, stamp)
                continue
            self.emit(stamp, meta, out)
            self.stats.processed += 1
            if submitted is not None:
                self.stats.latencies.append(time.perf_counter() - submitted)

    def finish(self, timeout: float = 600.0) -> None:
        """End of stream, from the caller's thread: process what is queued, stop the worker, flush."""
        end = time.perf_counter() + timeout
        while time.perf_counter() < end and self._worker.is_alive():
            with self._lock:
                if not len(self.queue):
                    break
            time.sleep(0.005)
        self.close()
        if self.stage is not None and self.stage.pending:
            self._call(self.stage.flush)

    def close(self) -> None:
        with self._lock:
            self._stop.set()
            self._wake.notify()
        if self._worker.is_alive():
            self._worker.join()
