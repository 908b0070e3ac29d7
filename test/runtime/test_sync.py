"""The approximate time synchroniser: grouping by stamp within slop, and every drop counted."""
from __future__ import annotations

from vistracker_ros.runtime import ApproximateSync

MS = 1_000_000


def test_groups_within_slop_keep_the_reference_stamp():
    sync = ApproximateSync(["image", "mask", "keypoints"], slop_ns=5 * MS)
    groups = []
    for i in range(10):
        t = i * 33 * MS
        groups += sync.add("mask", t + 2 * MS, f"m{i}")
        groups += sync.add("image", t, f"i{i}")
        groups += sync.add("keypoints", t - 3 * MS, f"k{i}")
    assert [g.stamp_ns for g in groups] == [i * 33 * MS for i in range(10)]
    assert all(g.items == {"image": f"i{i}", "mask": f"m{i}", "keypoints": f"k{i}"} for i, g in enumerate(groups))
    assert sync.pending() == 0 and not sync.dropped


def test_missing_partner_drops_with_reason_and_goes_on():
    drops = []
    sync = ApproximateSync(["image", "mask"], slop_ns=5 * MS, on_drop=lambda *a: drops.append(a))
    out = []
    for i in range(6):
        t = i * 33 * MS
        out += sync.add("image", t, i)
        if i != 2:  # the mask of frame 2 never comes
            out += sync.add("mask", t + MS, i)
    assert [g.items["image"] for g in out] == [0, 1, 3, 4, 5]
    assert drops == [("image", 66 * MS, "no match within slop")]


def test_out_of_order_repeated_and_overflow_are_counted():
    sync = ApproximateSync(["a", "b"], slop_ns=0, queue_size=3)
    assert sync.add("a", 10, "x") == []
    assert sync.add("a", 10, "again") == []
    assert sync.add("a", 5, "late") == []
    for t in (20, 30, 40):
        sync.add("a", t, t)
    assert sync.dropped == {"repeated stamp": 1, "stamp out of order": 1, "queue full": 1}
    groups = sync.add("b", 30, "b30")
    assert len(groups) == 1 and groups[0].items == {"a": 30, "b": "b30"}
    assert sync.dropped["no match within slop"] == 1  # a@20 can never match now
    sync.flush()
    assert sync.dropped["unmatched at end of stream"] == 1 and sync.pending() == 0


def test_pose_join_pairs_poses_by_stamp_and_lets_frames_without_one_go_in_order():
    from vistracker_ros.runtime import Group, PoseJoin

    dropped, missing = [], []
    join = PoseJoin(0, 4, on_drop=lambda s, r: dropped.append((s, r)), on_missing=missing.append)
    g = lambda s: Group(s, {})  # noqa: E731
    assert join.add_pose(1, "p1") == []
    assert [(x.stamp_ns, p) for x, p in join.add_frame(g(1), True)] == [(1, "p1")]
    # A frame that needs no pose goes at once; one that needs it waits, and so does what follows it.
    assert [(x.stamp_ns, p) for x, p in join.add_frame(g(2), False)] == [(2, None)]
    assert join.add_frame(g(3), True) == []
    assert join.add_frame(g(4), False) == []
    # A later pose: frame 3's never came, so 3 goes without one (counted) and 4 after it.
    assert [(x.stamp_ns, p) for x, p in join.add_pose(5, "p5")] == [(3, None), (4, None)]
    assert missing == [3] and join.pending() == 1
    # A pose whose frame never comes is dropped once a later frame has gone.
    assert [(x.stamp_ns, p) for x, p in join.add_frame(g(6), False)] == [(6, None)]
    assert dropped == [(5, "no frame for this pose")]
    assert join.add_frame(g(7), True) == []
    assert [(x.stamp_ns, p) for x, p in join.flush()] == [(7, None)] and missing == [3, 7]
