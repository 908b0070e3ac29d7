"""An approximate time synchroniser: groups messages from several inputs by header stamp.

message_filters has no wheel here, so this is our own, ROS-free so it is tested without
a graph. Each input has a bounded queue; a group is emitted as soon as every input holds
a message within ``slop`` of the newest arrival; whatever a group leaves behind that is
older than it can no longer be matched and is dropped with a reason. Within one input,
stamps must increase: a repeated or earlier stamp is rejected.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["PARTNER_REJECTED", "ApproximateSync", "Group", "PoseJoin"]

PARTNER_REJECTED = "another message of the frame rejected"


@dataclass
class Group:
    """One synchronised set: ``stamp_ns`` of the reference (first) input and each input's item."""

    stamp_ns: int
    items: dict[str, Any]


class ApproximateSync:
    """``add(name, stamp_ns, item)`` → the groups completed by that message (zero or one).

    ``on_drop(name, stamp_ns, reason)`` hears about every message that will never be part
    of a group; ``dropped`` counts them by reason.
    """

    def __init__(self, names: list[str], slop_ns: int, queue_size: int = 10,
                 on_drop: Callable[[str, int, str], None] | None = None) -> None:
        if not names:
            raise ValueError("a synchroniser needs at least one input")
        if slop_ns < 0 or queue_size < 1:
            raise ValueError(f"slop {slop_ns} ns must be ≥ 0 and queue size {queue_size} ≥ 1")
        self.names = list(names)
        self.slop_ns = int(slop_ns)
        self.queue_size = int(queue_size)
        self.queues: dict[str, deque[tuple[int, Any]]] = {n: deque() for n in self.names}
        self.last_stamp: dict[str, int | None] = {n: None for n in self.names}
        self.dropped: Counter[str] = Counter()
        self.on_drop = on_drop
        self._discarded: deque[int] = deque(maxlen=4 * queue_size)  # stamps of frames with a rejected message

    def _drop(self, name: str, stamp_ns: int, reason: str) -> None:
        self.dropped[reason] += 1
        if self.on_drop is not None:
            self.on_drop(name, stamp_ns, reason)

    def discard(self, stamp_ns: int) -> None:
        """A message of the frame at ``stamp_ns`` was rejected: its partners, queued or still to
        come, are dropped at once as ``PARTNER_REJECTED`` instead of waiting for a match."""
        self._discarded.append(stamp_ns)
        for name, queue in self.queues.items():
            for entry in [e for e in queue if abs(e[0] - stamp_ns) <= self.slop_ns]:
                queue.remove(entry)
                self._drop(name, entry[0], PARTNER_REJECTED)

    def add(self, name: str, stamp_ns: int, item: Any) -> list[Group]:
        if name not in self.queues:
            raise KeyError(f"unknown input {name!r}; inputs are {self.names}")
        if any(abs(stamp_ns - bad) <= self.slop_ns for bad in self._discarded):
            self._drop(name, stamp_ns, PARTNER_REJECTED)
            return []
        last = self.last_stamp[name]
        if last is not None and stamp_ns <= last:
            self._drop(name, stamp_ns, "repeated stamp" if stamp_ns == last else "stamp out of order")
            return []
        self.last_stamp[name] = stamp_ns
        queue = self.queues[name]
        queue.append((stamp_ns, item))
        groups = self._match(stamp_ns)
        while len(queue) > self.queue_size:
            old, _ = queue.popleft()
            self._drop(name, old, "queue full")
        return groups

    def _match(self, pivot: int) -> list[Group]:
        chosen: dict[str, int] = {}
        for name, queue in self.queues.items():
            best = None
            for k, (stamp, _) in enumerate(queue):
                gap = abs(stamp - pivot)
                if gap <= self.slop_ns and (best is None or gap < abs(queue[best][0] - pivot)):
                    best = k
            if best is None:
                return []
            chosen[name] = best
        items = {}
        for name, k in chosen.items():
            queue = self.queues[name]
            for _ in range(k):  # older than the match: their partners are gone
                stamp, _ = queue.popleft()
                self._drop(name, stamp, "no match within slop")
            items[name] = queue.popleft()
        ref = self.names[0]
        return [Group(items[ref][0], {n: items[n][1] for n in self.names})]

    def pending(self) -> int:
        """Messages waiting for partners."""
        return sum(len(q) for q in self.queues.values())

    def flush(self) -> None:
        """Drop everything still waiting (end of stream), counting it."""
        for name, queue in self.queues.items():
            while queue:
                stamp, _ = queue.popleft()
                self._drop(name, stamp, "unmatched at end of stream")


class PoseJoin:
    """Joins an optional per-frame item (an object pose) to complete frames by stamp, in order.

    ``add_frame(group, needs_pose)`` and ``add_pose(stamp, pose)`` → the (group, pose or None)
    pairs ready to go, in frame order. A frame that needs no pose goes as soon as the frames
    before it have; one that needs a pose waits for it, and goes without one (``on_missing``)
    once a later pose has come, or ``queue_size`` frames wait. A pose no frame takes is dropped
    (``on_drop``) once a later frame has gone or ``queue_size`` poses wait.
    """

    def __init__(self, slop_ns: int, queue_size: int, on_drop: Callable[[int, str], None] | None = None,
                 on_missing: Callable[[int], None] | None = None) -> None:
        self.slop_ns, self.queue_size = int(slop_ns), int(queue_size)
        self.frames: deque[tuple[Group, bool]] = deque()
        self.poses: deque[tuple[int, Any]] = deque()
        self.on_drop, self.on_missing = on_drop, on_missing

    def pending(self) -> int:
        return len(self.frames) + len(self.poses)

    def add_frame(self, group: Group, needs_pose: bool) -> list[tuple[Group, Any]]:
        self.frames.append((group, needs_pose))
        return self._release()

    def add_pose(self, stamp_ns: int, pose: Any) -> list[tuple[Group, Any]]:
        self.poses.append((stamp_ns, pose))
        return self._release()

    def flush(self) -> list[tuple[Group, Any]]:
        """Everything still waiting goes (the end of a stream)."""
        return self._release(final=True)

    def _release(self, final: bool = False) -> list[tuple[Group, Any]]:
        out = []
        while self.frames:
            group, needs = self.frames[0]
            stamp = group.stamp_ns
            while self.poses and self.poses[0][0] < stamp - self.slop_ns:  # older than any frame left
                old, _ = self.poses.popleft()
                if self.on_drop is not None:
                    self.on_drop(old, "no frame for this pose")
            pose = None
            if self.poses and abs(self.poses[0][0] - stamp) <= self.slop_ns:
                pose = self.poses.popleft()[1]
            elif needs and not (final or self.poses or len(self.frames) > self.queue_size):
                break  # its pose may still come
            elif needs and self.on_missing is not None:
                self.on_missing(stamp)
            self.frames.popleft()
            out.append((group, pose))
        while len(self.poses) > self.queue_size:
            old, _ = self.poses.popleft()
            if self.on_drop is not None:
                self.on_drop(old, "queue full")
        return out
