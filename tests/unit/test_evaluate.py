"""evaluate: hand-computed cases for MAPE, RMSE, lag and the degenerate inputs."""

from __future__ import annotations

import numpy as np
import pytest

from follow.errors import RecordingError
from follow.evaluate import Trajectory, estimate_lag_s, evaluate, mape_pct, nearest_pairs

TCP0 = np.array([-0.367, -0.338, 0.432])


def _ref(duration_s: float = 10.0, rate_hz: float = 30.0) -> Trajectory:
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    p = TCP0 + np.stack([0.1 * np.sin(0.8 * t), 0.08 * np.sin(0.5 * t + 1.0), 0.05 * np.cos(0.6 * t)], axis=1)
    return Trajectory(t, p)


def test_mape_hand_computed() -> None:
    # |1-1.1|/1 = 0.1, |2-1.8|/2 = 0.1, |4-4|/4 = 0 → mean 0.0667 → 6.667 %
    assert mape_pct(np.array([1.0, 2.0, 4.0]), np.array([1.1, 1.8, 4.0])) == pytest.approx(100 * 0.2 / 3)


def test_constant_offset_gives_known_mape_and_rmse() -> None:
    t = np.linspace(0, 5, 501)
    ref = Trajectory(t, np.tile([0.5, -0.4, 0.25], (t.size, 1)))
    offset = np.array([0.005, -0.002, 0.0])
    run = Trajectory(t, ref.p_m + offset)
    ev = evaluate(ref, run)
    assert ev.axis("x").mape_pct == pytest.approx(100 * 0.005 / 0.5)   # 1 %
    assert ev.axis("y").mape_pct == pytest.approx(100 * 0.002 / 0.4)   # 0.5 %
    assert ev.axis("z").mape_pct == pytest.approx(0.0, abs=1e-9)
    assert ev.axis("x").accuracy_pct == pytest.approx(99.0)
    assert ev.axis("x").rmse_mm == pytest.approx(5.0)
    assert ev.axis("y").max_mm == pytest.approx(2.0)
    assert ev.rmse_3d_mm == pytest.approx(np.hypot(5.0, 2.0))


def test_known_delay_gives_that_lag() -> None:
    ref = _ref()
    delay = 0.037
    t_run = np.arange(0.0, 10.0, 0.002)
    shifted = _ref(20.0, 500.0)  # dense, then delayed: robot(t) = ref(t − delay)
    p_run = shifted.at(t_run - delay)
    lag, note = estimate_lag_s(ref, Trajectory(t_run, p_run))
    assert lag == pytest.approx(delay, abs=0.0005)
    assert note == ""


def test_interpolation_association() -> None:
    # robot sampled coarsely on a straight line: interpolation at reference stamps is exact
    t_ref = np.array([0.25, 0.5, 0.75])
    ref = Trajectory(t_ref, np.stack([0.4 + t_ref, np.full(3, 0.3), np.full(3, 0.2)], axis=1))
    run = Trajectory(np.array([0.0, 1.0]), np.array([[0.4, 0.3, 0.2], [1.4, 0.3, 0.2]]))
    ev = evaluate(ref, run)
    assert ev.axis("x").rmse_mm == pytest.approx(0.0, abs=1e-9)
    assert ev.samples == 3


def test_reference_near_zero_reports_undefined_mape() -> None:
    t = np.linspace(0, 2, 100)
    ref = Trajectory(t, np.stack([0.3 + 0.0 * t, 0.02 * np.sin(3 * t), 0.3 + 0.0 * t], axis=1))
    ev = evaluate(ref, Trajectory(t, ref.p_m + 0.001))
    assert ev.axis("y").mape_pct is None
    assert "MAPE is undefined" in ev.axis("y").note
    assert ev.axis("y").rmse_mm == pytest.approx(1.0)
    assert ev.axis("x").mape_pct is not None


def test_no_overlap_is_a_clear_error() -> None:
    ref = _ref()
    run = Trajectory(ref.t_s + 100.0, ref.p_m)
    with pytest.raises(RecordingError, match="do not overlap"):
        evaluate(ref, run)


def test_still_reference_has_no_lag() -> None:
    t = np.linspace(0, 2, 100)
    ref = Trajectory(t, np.tile(TCP0, (t.size, 1)))
    ev = evaluate(ref, ref)
    assert ev.lag_s is None
    assert "lag undefined" in ev.lag_note


def test_trajectory_drops_nan_and_sorts() -> None:
    tr = Trajectory(np.array([2.0, 0.0, 1.0, 1.0]), np.array([[2, 0, 0], [0, 0, 0], [np.nan, 0, 0], [1, 0, 0]], float))
    assert list(tr.t_s) == [0.0, 1.0, 2.0]
    assert list(tr.p_m[:, 0]) == [0.0, 1.0, 2.0]


def test_joint_smoothness_of_a_known_motion() -> None:
    from follow.evaluate import joint_smoothness

    t = np.arange(0.0, 2.0, 0.002)
    q = np.zeros((t.size, 6))
    q[:, 0] = 0.5 * 3.0 * t**2  # constant 3 rad/s² on joint 0
    s = joint_smoothness(t, q)
    assert s is not None
    assert s.peak_accel_rad_s2 == pytest.approx(3.0, rel=1e-6)
    assert s.p99_jerk_rad_s3 == pytest.approx(0.0, abs=1e-3)
    assert s.peak_speed_rad_s == pytest.approx(3.0 * 2.0, rel=2e-3)


def _line(t_s: list[float], x0_m: float = 0.1) -> Trajectory:
    t = np.asarray(t_s, dtype=float)
    return Trajectory(t, np.stack([x0_m + t, np.full_like(t, 0.2), np.full_like(t, 0.3)], axis=-1))


def test_nearest_pairs_walk_the_sparser_trajectory_and_take_the_earlier_on_a_tie() -> None:
    ref = _line([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])  # denser
    run = _line([0.05, 0.21, 0.33, 0.9])  # 0.05 is half-way between 0.0 and 0.1; 0.9 has no partner
    i_ref, i_run = nearest_pairs(ref, run, max_diff_s=0.05)
    assert i_run.tolist() == [0, 1, 2] and i_ref.tolist() == [0, 2, 3]
    i_ref, i_run = nearest_pairs(run, ref, max_diff_s=0.05)  # the roles swapped: the same pairs
    assert i_ref.tolist() == [0, 1, 2] and i_run.tolist() == [0, 2, 3]
    assert nearest_pairs(ref, run, max_diff_s=0.0101)[0].tolist() == [2]  # only 0.21 ↔ 0.2 is that close


def test_nearest_association_scores_the_pairs_only() -> None:
    ref = _line([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    run = Trajectory(np.array([0.1, 0.3, 0.5]), np.array([[0.2 + 0.003, 0.2, 0.3], [0.4, 0.2, 0.3 + 0.004],
                                                           [0.6, 0.2, 0.3]]))
    ev = evaluate(ref, run, association="nearest")
    assert ev.samples == 3 and ev.association == "nearest"
    assert ev.error_3d_mm["max"] == pytest.approx(4.0) and ev.error_3d_mm["min"] == pytest.approx(0.0, abs=1e-9)
    assert ev.error_3d_mm["median"] == pytest.approx(3.0) and ev.rmse_3d_mm == pytest.approx(np.sqrt(25 / 3))
    with pytest.raises(RecordingError, match="pose pairs lie within"):
        evaluate(ref, Trajectory(np.array([0.05, 0.25]), run.p_m[:2]), association="nearest", max_diff_s=0.01)
