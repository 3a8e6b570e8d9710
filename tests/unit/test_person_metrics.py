"""What a person sees: stillness at the reference's rest, target jumps, no-hand reference frames — on trajectories
built with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.evaluate import (
    Trajectory,
    between_hand_frames,
    evaluate,
    hand_presence,
    rest_windows,
    stillness,
    target_jumps,
)
from follow.formats.trajectories import load_trajectory, write_csv

TCP0 = np.array([-0.367, -0.338, 0.432])
FRAME_S = 1.0 / 30.0


def _resting_reference() -> Trajectory:
    """30 Hz, 0–6 s along x: rest 0–3 s, move 3–3.5, pause 3.5–3.9 (0.4 s: too short), move 3.9–4, rest 4–6 s."""
    t = np.arange(181) / 30.0
    x = np.interp(t, [0.0, 3.0, 3.5, 3.9, 4.0, 6.0], [0.0, 0.0, 0.05, 0.05, 0.06, 0.06])
    return Trajectory(t, TCP0 + np.stack([x, np.zeros_like(t), np.zeros_like(t)], axis=1))


def _triangle(t: np.ndarray, amplitude: float, period_s: float) -> np.ndarray:
    """A triangle wave between −amplitude and +amplitude, 0 at t = 0, rising (vertices every quarter period)."""
    knots = np.arange(0.0, t[-1] + period_s, period_s / 4)
    wave: np.ndarray = np.interp(t, knots, amplitude * np.resize([0.0, 1.0, 0.0, -1.0], knots.size))
    return wave


def test_rest_windows_drop_settling_and_short_pauses() -> None:
    windows = rest_windows(_resting_reference())
    assert len(windows) == 2  # the 0.4 s pause is shorter than the 0.5 s settling: nothing
    assert windows[0] == pytest.approx((0.5, 3.0))
    assert windows[1] == pytest.approx((4.5, 6.0))


def test_stillness_known_path_p2p_and_std() -> None:
    ref = _resting_reference()
    t = np.arange(6001) / 1000.0  # 1 kHz: every vertex of the triangle is a sample
    amplitude_m, period_s = 0.001, 0.5
    x = _triangle(t, amplitude_m, period_s)
    y = np.where(t < 4.25, 0.0, 0.003)  # steps by 3 mm between the windows: pooled std around each window's mean is 0
    robot = Trajectory(t, TCP0 + np.stack([x, y, np.zeros_like(t)], axis=1))
    st = stillness(ref, robot)
    assert st is not None
    assert st.windows == 2
    assert st.rest_s == pytest.approx(2.5 + 1.5)
    assert st.path_mm_s == pytest.approx(4 * 1.0 / period_s, rel=1e-9)  # |v| = 4 A f everywhere: 8 mm/s
    assert st.p2p_mm == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    assert st.std_mm[0] == pytest.approx(1.0 / np.sqrt(3.0), rel=1e-3)  # a triangle wave's std, A / √3
    assert st.std_mm[1:] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert st.p2p_max_mm == pytest.approx(2.0) and st.std_max_mm == pytest.approx(st.std_mm[0])
    assert evaluate(ref, robot).stillness == st


def test_stillness_is_none_without_rest() -> None:
    t = np.arange(150) / 30.0
    moving = Trajectory(t, TCP0 + np.stack([0.05 * np.sin(t), 0.02 * t, np.zeros_like(t)], axis=1))
    assert rest_windows(moving) == []
    assert stillness(moving, moving) is None
    d = evaluate(moving, moving).to_dict()
    assert d["stillness"] is None and d["target_jumps"] is None
    assert (d["no_hand_frames"], d["target_frames_without_hand"], d["target_coverage"]) == (0, None, None)


def _waving_targets(hop_every: int, drop: int | None = None) -> Trajectory:
    """A fingertip waving at up to 2.5 m/s (1 Hz, x) that hops 35 mm (y) to a neighbouring finger and back on every
    ``hop_every``-th frame; frame ``drop`` missing (no target)."""
    i = np.arange(300)
    t = i * FRAME_S
    omega = 2 * np.pi * 1.0
    x = 2.5 / omega * np.sin(omega * t)  # peak 2.5 m/s, 83 mm between frames; 15.7 m/s² at most
    y = np.where((i % hop_every == 0) & (i > 0), 0.035, 0.0)
    p = np.stack([x, y, np.full(t.shape, 0.8)], axis=1)
    keep = i != drop if drop is not None else np.ones(i.shape, bool)
    return Trajectory(t[keep], p[keep])


def test_fast_motion_is_not_a_jump() -> None:
    jumps = target_jumps(_waving_targets(hop_every=10**6))
    assert (jumps.count, jumps.triples) == (0, 298)


def test_hops_between_fingertips_are_counted_exactly() -> None:
    jumps = target_jumps(_waving_targets(hop_every=10))
    # frames 10, 20, ..., 290 hop: second difference 70 mm there, 35 mm (< 50) beside them
    assert (jumps.count, jumps.triples) == (29, 298)
    assert jumps.fraction == pytest.approx(29 / 298)
    assert target_jumps(_waving_targets(hop_every=10), threshold_m=0.030).count == 3 * 29  # the neighbours too


def test_jump_triples_skip_a_dropped_frame() -> None:
    jumps = target_jumps(_waving_targets(hop_every=10, drop=155))
    # 299 messages, 297 triples; the two centred beside the missing frame span a double gap
    assert (jumps.count, jumps.triples) == (29, 295)
    assert target_jumps(Trajectory(np.zeros(0), np.zeros((0, 3)))).fraction is None


def _reference_with_gap(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """A 30 Hz CSV reference over 0–4 s with no hand in view for frames 30–60 (1.0–2.0 s): rows of nan."""
    t = np.arange(121) * FRAME_S
    p = TCP0 + np.stack([0.05 * np.sin(t), 0.03 * np.cos(t), 0.02 * t], axis=1)
    gap = (np.arange(121) >= 30) & (np.arange(121) <= 60)
    path = tmp_path / "ref.csv"
    lines = ["t,x,y,z"] + [f"{ti:.6f},nan,nan,nan" if g else f"{ti:.6f},{x:.6f},{y:.6f},{z:.6f}"
                           for ti, g, (x, y, z) in zip(t, gap, p, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path, t, gap


def test_csv_nan_rows_are_no_hand_frames(tmp_path: Path) -> None:
    path, t, gap = _reference_with_gap(tmp_path)
    ref = load_trajectory(path)
    assert ref.t_s.size == 121 - 31
    assert ref.no_hand_t_s == pytest.approx(t[gap], abs=1e-6)
    again = tmp_path / "again.csv"
    write_csv(again, ref)
    assert again.read_text() == path.read_text()  # the nan rows written back in place
    tum = tmp_path / "ref.tum"
    tum.write_text("0 1 2 3 0 0 0 1\n0.1 nan nan nan 0 0 0 1\n0.2 1 2 3 0 0 0 1\n")
    as_before = load_trajectory(tum)  # TUM: non-finite rows dropped, as before; no no-hand frames
    assert as_before.t_s.tolist() == [0.0, 0.2] and as_before.no_hand_t_s.size == 0


def test_no_hand_frames_leave_accuracy_and_count_false_targets(tmp_path: Path) -> None:
    path, t, gap = _reference_with_gap(tmp_path)
    ref = load_trajectory(path)
    # the arm follows the hand exactly, and drives 0.3 m off (to the furniture) while there is none
    t_run = np.arange(0.0, 4.0 + 1e-9, 0.002)
    truth = TCP0 + np.stack([0.05 * np.sin(t_run), 0.03 * np.cos(t_run), 0.02 * t_run], axis=1)
    away = (t_run > 1.0 - FRAME_S + 0.003) & (t_run < 2.0 + FRAME_S - 0.003)  # strictly between the hand frames
    robot = Trajectory(t_run, truth + np.where(away, 0.3, 0.0)[:, None] * np.array([1.0, 0.0, 0.0]))
    targets = Trajectory(t, np.tile([0.02, 0.03, 1.05], (t.size, 1)))  # a target in every frame, hand or not
    ev = evaluate(ref, robot, targets=targets)
    assert ev.samples == 121 - 31
    assert ev.rmse_3d_mm == pytest.approx(0.0, abs=1e-3)  # the CSV's 6 decimals
    assert ev.lag_s == pytest.approx(0.0, abs=0.002)
    assert any("31 reference frames have no hand" in w for w in ev.warnings)
    assert ev.hand is not None
    assert (ev.hand.no_hand_frames, ev.hand.target_frames_without_hand, ev.hand.target_coverage) == (31, 31, 1.0)
    d = ev.to_dict()
    assert (d["no_hand_frames"], d["target_frames_without_hand"], d["target_coverage"]) == (31, 31, 1.0)
    # every other frame with a hand got a target: coverage 45 of 90; targets only in hand frames: none without
    hand_t = t[~gap]
    half = hand_presence(ref, Trajectory(hand_t[::2], np.zeros((hand_t[::2].size, 3))))
    assert half.target_frames_without_hand == 0 and half.target_coverage == pytest.approx(45 / 90)
    assert hand_presence(ref, Trajectory(np.zeros(0), np.zeros((0, 3)))).target_coverage == 0.0
    assert hand_presence(ref, None).target_frames_without_hand is None


def test_nearest_association_drops_poses_beside_a_no_hand_frame(tmp_path: Path) -> None:
    path, t, _ = _reference_with_gap(tmp_path)
    ref = load_trajectory(path)
    t_hand = ref.t_s[::2]
    t_run = np.sort(np.append(t_hand, t[29] + 0.25 * FRAME_S))  # 8 ms after the last hand frame, before the gap
    p_run = ref.at(t_run)
    p_run[np.searchsorted(t_run, t[29] + 0.25 * FRAME_S)] += [0.3, 0.0, 0.0]  # off towards the furniture
    ev = evaluate(ref, Trajectory(t_run, p_run), association="nearest")
    assert ev.samples == t_hand.size  # the pose beside the gap is left out
    assert ev.rmse_3d_mm == pytest.approx(0.0, abs=1e-9)
    assert between_hand_frames(ref, np.array([t[29], t[29] + 0.01, t[28] + 0.01, t[61] - 0.01, t[62]])).tolist() == [
        True, False, True, False, True]


def test_a_reference_without_a_hand_says_so(tmp_path: Path) -> None:
    """An empty-room session (every reference row nan) cannot be scored, and the error says why, not 'too few
    rows'."""
    from follow.errors import RecordingError

    path = tmp_path / "empty.ref.csv"
    write_csv(path, Trajectory(np.zeros(0), np.zeros((0, 3)), no_hand_t_s=np.arange(15) * FRAME_S))
    ref = load_trajectory(path)
    assert ref.t_s.size == 0 and ref.no_hand_t_s.size == 15
    robot = Trajectory(np.arange(100) * 0.002, np.tile(TCP0, (100, 1)))
    with pytest.raises(RecordingError, match=r"0 frame\(s\) with a hand in view and 15 without"):
        evaluate(ref, robot)
