"""Online identification of the command → motion delay (follow.latency): pure delays, a servoJ-like plant, standstill
and forgetting, non-finite samples, delays beyond the search, measurement noise, and a property test."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from follow.latency import DelayEstimator

FloatArray = NDArray[np.float64]
PERIODS = (0.002, 0.008)
DELAYS_CYCLES = (0, 1, 17, 35, 100)
Q_HOME_RAD = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])


def _multisine(period_s: float, duration_s: float = 8.0, seed: int = 0, speed_scale: float = 1.0) -> FloatArray:
    """A smooth random-ish joint command (samples, 6) rad: per joint 8 sines of 0.1–1.5 Hz with random phases,
    scaled to RMS joint speeds from 0.05 to 0.5 rad/s (times ``speed_scale``), around a home pose."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration_s / period_s)) * period_s
    q = np.empty((t.size, 6))
    for j, rms in enumerate(np.geomspace(0.05, 0.5, 6) * speed_scale):
        f = rng.uniform(0.1, 1.5, 8)
        phase = rng.uniform(0.0, 2.0 * np.pi, 8)
        amp = rng.uniform(0.5, 1.0, 8) / (2.0 * np.pi * f)
        qj = (amp * np.sin(2.0 * np.pi * f * t[:, None] + phase)).sum(axis=1)
        q[:, j] = Q_HOME_RAD[j] + qj * rms / np.sqrt(np.mean(np.gradient(qj, period_s) ** 2))
    return q


def _delayed(q: FloatArray, k: int) -> FloatArray:
    """``q`` delayed by ``k`` samples exactly (the first sample held before it)."""
    return np.vstack([np.repeat(q[:1], k, axis=0), q[: len(q) - k]]) if k else q.copy()


def _fractionally_delayed(q: FloatArray, cycles: float) -> FloatArray:
    """``q`` delayed by a fractional number of samples (negative: advanced), interpolated linearly (smooth enough)."""
    t = np.arange(len(q)) - cycles
    return np.stack([np.interp(t, np.arange(len(q)), q[:, j]) for j in range(q.shape[1])], axis=1)


def _feed(est: DelayEstimator, q_command: FloatArray, q_measured: FloatArray) -> float | None:
    for c, m in zip(q_command, q_measured, strict=True):
        est.update(c, m)
    return est.delay_s


def _servoj_plant(q_command: FloatArray, period_s: float, gain: float, lookahead_s: float, delay_s: float,
                  a_max: float = 40.0, v_max: float = math.pi) -> FloatArray:
    """A servoJ-like arm: per joint, acceleration = gain·(target(t − d) − q − L·q̇), clipped to ±a_max rad/s², speed
    clipped to ±v_max rad/s, semi-implicit Euler at the period. The target at t − d is interpolated linearly between
    the commands sent so far; row i is the position measured in cycle i, before that cycle's command acts."""
    q = q_command[0].copy()
    v = np.zeros_like(q)
    measured = np.empty_like(q_command)
    for i in range(len(q_command)):
        measured[i] = q
        s = max(i - delay_s / period_s, 0.0)
        j = math.floor(s)
        frac = s - j
        target = q_command[j] if j >= i else (1.0 - frac) * q_command[j] + frac * q_command[j + 1]
        a = np.clip(gain * (target - q - lookahead_s * v), -a_max, a_max)
        v = np.clip(v + a * period_s, -v_max, v_max)
        q = q + v * period_s
    return measured


# 1. pure delays ------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("k", DELAYS_CYCLES)
def test_a_pure_delay_is_identified_within_half_a_cycle(period_s: float, k: int) -> None:
    q = _multisine(period_s)
    est = DelayEstimator(period_s, max_delay_s=1.0)
    delay = _feed(est, q, _delayed(q, k))
    assert delay is not None, est.status
    assert abs(delay - k * period_s) < 0.5 * period_s
    assert est.status == "identified"
    assert est.correlation > 0.99


def test_the_test_command_spans_a_few_cm_per_s_to_half_a_rad_per_s() -> None:
    q = _multisine(0.002)
    rms = np.sqrt(np.mean((np.diff(q, axis=0) / 0.002) ** 2, axis=0))
    assert rms == pytest.approx(np.geomspace(0.05, 0.5, 6), rel=0.02)
    est = DelayEstimator(0.002)
    _feed(est, q, q)
    assert est.command_speed_rad_s == pytest.approx(float(np.sqrt(np.mean(rms**2))), rel=0.3)


# 2. a servoJ-like plant ----------------------------------------------------------------------------------------------

def test_the_plant_lags_a_ramp_by_its_delay_plus_lookahead() -> None:
    period_s, v = 0.002, 0.2
    t = np.arange(3000) * period_s
    ramp = Q_HOME_RAD + np.outer(v * t, np.ones(6))
    measured = _servoj_plant(ramp, period_s, gain=2000.0, lookahead_s=0.03, delay_s=0.005)
    lag_s = (ramp[-1] - measured[-1]) / v
    assert lag_s == pytest.approx(np.full(6, 0.035), abs=2e-4)


@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize(("gain", "lookahead_s", "delay_s", "tol_s"), [(2000.0, 0.03, 0.005, 0.004),
                                                                     (300.0, 0.1, 0.04, 0.008)])
def test_a_servoj_plant_is_identified_as_delay_plus_lookahead(period_s: float, gain: float, lookahead_s: float,
                                                              delay_s: float, tol_s: float) -> None:
    q = _multisine(period_s, seed=3)
    measured = _servoj_plant(q, period_s, gain, lookahead_s, delay_s)
    est = DelayEstimator(period_s)
    identified = _feed(est, q, measured)
    assert identified is not None, est.status
    assert identified == pytest.approx(delay_s + lookahead_s, abs=tol_s)
    assert est.correlation > 0.98


# 3. no motion, forgetting, non-finite samples ------------------------------------------------------------------------

@pytest.mark.parametrize("noise_rad", [0.0, 1e-4])
def test_no_motion_identifies_nothing(noise_rad: float) -> None:
    est = DelayEstimator(0.002)
    q = np.tile(Q_HOME_RAD, (3000, 1))
    measured = q + np.random.default_rng(0).normal(0.0, noise_rad, q.shape)
    assert _feed(est, q, measured) is None
    assert est.status == "not excited"
    assert est.command_speed_rad_s == 0.0


@pytest.mark.parametrize("period_s", PERIODS)
def test_motion_then_a_long_standstill_is_forgotten(period_s: float) -> None:
    window_s, k = 2.0, 17
    motion = _multisine(period_s, speed_scale=0.3)  # RMS ≈ 0.08 rad/s over the joints
    hold = np.repeat(motion[-1:], round(3.5 * window_s / period_s), axis=0)
    q = np.vstack([motion, hold])
    measured = _delayed(q, k)
    est = DelayEstimator(period_s, window_s=window_s)
    moving = _feed(est, motion, measured[: len(motion)])
    assert moving is not None
    assert moving == pytest.approx(k * period_s, abs=0.5 * period_s)
    speed_moving = est.command_speed_rad_s
    assert _feed(est, hold, measured[len(motion):]) is None
    assert est.status == "not excited"
    # the forgotten RMS speed decays as exp(−t / (2·window_s)): below min_speed_rad_s after 3.5 windows
    assert est.command_speed_rad_s == pytest.approx(speed_moving * math.exp(-3.5 / 2.0), rel=0.05)
    assert est.command_speed_rad_s < est.min_speed_rad_s


def test_reset_forgets_everything() -> None:
    q = _multisine(0.002, duration_s=4.0)
    est = DelayEstimator(0.002)
    assert _feed(est, q, _delayed(q, 10)) is not None
    est.reset()
    assert est.delay_s is None
    assert est.correlation == 0.0
    assert est.status == "too few samples"
    assert _feed(est, q[:200], q[:200]) is None  # fewer samples than the lags plus half a window
    assert est.status == "too few samples"


@pytest.mark.parametrize(("which", "bad"), [("command", math.nan), ("measured", math.nan), ("measured", math.inf)])
def test_a_non_finite_sample_is_skipped(which: str, bad: float) -> None:
    q = _multisine(0.002, duration_s=5.0)
    measured = _delayed(q, 17)
    skip = 1234
    poisoned = DelayEstimator(0.002)
    skipped = DelayEstimator(0.002)
    for i, (c, m) in enumerate(zip(q, measured, strict=True)):
        if i == skip:
            c, m = c.copy(), m.copy()
            (c if which == "command" else m)[2] = bad
            poisoned.update(c, m)
            continue
        poisoned.update(c, m)
        skipped.update(c, m)
    assert poisoned.delay_s is not None
    assert poisoned.delay_s == skipped.delay_s
    assert poisoned.correlation == skipped.correlation
    assert poisoned.delay_s == pytest.approx(17 * 0.002, abs=0.001)


# 4. delays beyond the search, and other implausible peaks ------------------------------------------------------------

@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("delay_s", [0.6, 0.8, 1.2])
def test_a_delay_beyond_max_delay_is_none_not_the_boundary(period_s: float, delay_s: float) -> None:
    q = _multisine(period_s)
    est = DelayEstimator(period_s, max_delay_s=0.5)
    assert _feed(est, q, _delayed(q, round(delay_s / period_s))) is None
    assert est.status in ("boundary", "weak peak")


@pytest.mark.parametrize("period_s", PERIODS)
def test_a_delay_just_inside_max_delay_is_identified(period_s: float) -> None:
    q = _multisine(period_s)
    k = round(0.45 / period_s)
    est = DelayEstimator(period_s, max_delay_s=0.5)
    delay = _feed(est, q, _delayed(q, k))
    assert delay is not None
    assert delay == pytest.approx(k * period_s, abs=0.5 * period_s)


@pytest.mark.parametrize("lead_cycles", [1.3, 5.0])
def test_a_measurement_that_leads_the_command_is_none(lead_cycles: float) -> None:
    q = _multisine(0.002)
    est = DelayEstimator(0.002)
    assert _feed(est, q, _fractionally_delayed(q, -lead_cycles)) is None
    assert est.status == "boundary"
    assert est.correlation > 0.99


def test_a_peak_less_than_a_cycle_before_zero_reads_as_no_delay() -> None:
    q = _multisine(0.002)
    est = DelayEstimator(0.002)
    assert _feed(est, q, _fractionally_delayed(q, -0.4)) == 0.0
    assert est.status == "identified"


def test_periodic_and_constant_velocity_motion_are_ambiguous() -> None:
    t = np.arange(4000) * 0.002
    sine = Q_HOME_RAD + np.outer(0.02 * np.sin(2.0 * np.pi * 4.0 * t), np.ones(6))  # 0.25 s period: two peaks
    est = DelayEstimator(0.002)
    assert _feed(est, sine, _delayed(sine, 30)) is None
    assert est.status == "ambiguous"
    ramp = Q_HOME_RAD + np.outer(0.2 * t, np.ones(6))  # every lag fits a ramp's velocity
    est = DelayEstimator(0.002)
    assert _feed(est, ramp, _delayed(ramp, 10)) is None
    assert est.status == "ambiguous"


def test_motion_unrelated_to_the_command_is_a_weak_peak() -> None:
    q = _multisine(0.002, seed=0)
    other = _multisine(0.002, seed=1)
    est = DelayEstimator(0.002)
    assert _feed(est, q, other) is None
    assert est.status == "weak peak"
    assert est.correlation < 0.5


# 5. measurement noise ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("k", DELAYS_CYCLES)
def test_noisy_measurements_identify_a_pure_delay_within_a_cycle(period_s: float, k: int) -> None:
    q = _multisine(period_s)
    measured = _delayed(q, k) + np.random.default_rng(k).normal(0.0, 1e-4, q.shape)
    est = DelayEstimator(period_s, max_delay_s=1.0)
    delay = _feed(est, q, measured)
    assert delay is not None, est.status
    assert delay >= 0.0
    assert abs(delay - k * period_s) < period_s
    assert 0.5 < est.correlation < 1.0


# 6. property ---------------------------------------------------------------------------------------------------------

@settings(max_examples=30, deadline=None, derandomize=True)
@given(k=st.integers(0, 200), period_s=st.sampled_from(PERIODS), seed=st.integers(0, 3))
def test_any_pure_delay_in_the_search_range_is_identified(k: int, period_s: float, seed: int) -> None:
    q = _multisine(period_s, seed=seed)
    est = DelayEstimator(period_s, max_delay_s=250 * period_s)
    delay = _feed(est, q, _delayed(q, k))
    assert delay is not None, est.status
    assert 0.0 <= delay < est.max_delay_s
    assert abs(delay - k * period_s) < 0.5 * period_s


# API -----------------------------------------------------------------------------------------------------------------

def test_before_any_data_nothing_is_identified() -> None:
    est = DelayEstimator(0.008)
    assert est.delay_s is None
    assert est.correlation == 0.0
    assert est.status == "too few samples"
    assert est.max_lag_cycles == 62  # ⌊0.5 / 0.008⌋


@pytest.mark.parametrize("kwargs", [{"period_s": 0.0}, {"period_s": math.nan}, {"period_s": 0.002, "max_delay_s": 0.003},
                                    {"period_s": 0.002, "window_s": 0.0}, {"period_s": 0.002, "min_speed_rad_s": -1.0},
                                    {"period_s": 0.002, "min_correlation": 1.5}])
def test_impossible_parameters_are_refused(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        DelayEstimator(**kwargs)


def test_joint_vectors_of_the_wrong_shape_are_refused() -> None:
    est = DelayEstimator(0.002)
    with pytest.raises(ValueError, match="shape"):
        est.update(np.zeros(5), np.zeros(6))


@pytest.mark.parametrize("period_s", PERIODS)
@pytest.mark.parametrize("cycles", [2.5, 4.375, 30.2])
def test_a_fractional_delay_is_resolved_below_a_cycle(period_s: float, cycles: float) -> None:
    q = _multisine(period_s)
    measured = _fractionally_delayed(q, cycles)
    est = DelayEstimator(period_s)
    delay = _feed(est, q, measured)
    assert delay is not None, est.status
    assert delay == pytest.approx(cycles * period_s, abs=0.15 * period_s)
