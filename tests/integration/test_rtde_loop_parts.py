"""The control loop's shared primitives: the seqlock goal slot and the bounded log ring."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np

from follow.live.control import COL, WIDTH, GoalSlot, LogRing


def test_goal_slot_gives_each_goal_once_and_none_for_no_target() -> None:
    slot = GoalSlot(mp.get_context("spawn"))
    assert slot.take(0.0) is None
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    slot.put(T, 12.5)
    got = slot.take(0.0)
    assert got is not None
    seq, pose, t_s = got
    assert pose is not None and np.allclose(pose, T) and t_s == 12.5
    assert slot.take(seq) is None
    slot.put(None, 13.0)
    got2 = slot.take(seq)
    assert got2 is not None and got2[1] is None and got2[2] == 13.0 and got2[0] > seq


def test_goal_slot_skips_a_write_in_progress() -> None:
    slot = GoalSlot(mp.get_context("spawn"))
    slot.put(np.eye(4), 1.0)
    slot._arr[0] += 1.0  # a writer is half-way (odd sequence)
    assert slot.take(0.0) is None


def test_log_ring_keeps_the_newest_rows_and_counts_the_dropped() -> None:
    ring = LogRing(mp.get_context("spawn"), rows=8)
    for i in range(5):
        ring.push(np.full(WIDTH, float(i)))
    first = ring.drain()
    assert first.dropped == 0 and first.column("t_s").tolist() == [0, 1, 2, 3, 4]
    for i in range(5, 25):
        ring.push(np.full(WIDTH, float(i)))
    second = ring.drain()
    assert second.dropped == 12 and second.column("t_s").tolist() == list(range(17, 25))
    assert second.q_command_rad.shape == (8, 6) and COL["t_s"] == 0
    assert ring.drain().rows.shape == (0, WIDTH)
