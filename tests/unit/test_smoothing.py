"""Target smoothers: deadband, One Euro, constant-velocity Kalman with latency prediction, the speed-adaptive
predictor; the smoothing section's ConfigErrors."""

from __future__ import annotations

import numpy as np
import pytest

from follow.errors import ConfigError
from follow.profile import SmoothingConfig, load_profile
from follow.smoothing import AdaptivePredictor, ConstantVelocityKalman, Deadband, OneEuro, Passthrough, make_smoother


def test_factory_builds_each_type() -> None:
    assert isinstance(make_smoother(SmoothingConfig(type="none")), Passthrough)
    assert isinstance(make_smoother(SmoothingConfig(type="one_euro")), OneEuro)
    k = make_smoother(SmoothingConfig(type="kalman", predict_s=0.01), latency_s=0.05)
    assert isinstance(k, ConstantVelocityKalman)
    assert k.horizon_s == pytest.approx(0.06)
    a = make_smoother(SmoothingConfig(type="adaptive", predict_s=0.045), latency_s=0.01)
    assert isinstance(a, AdaptivePredictor)
    assert a.horizon_s == pytest.approx(0.055)


def test_deadband_moves_only_by_a_centimetre_or_more() -> None:
    d = Deadband(0.01)
    assert np.allclose(d.update(np.zeros(3), 0.0), 0.0)
    assert np.allclose(d.update(np.array([0.009, 0, 0]), 0.1), 0.0)
    assert np.allclose(d.update(np.array([0.0101, 0, 0]), 0.2), [0.0101, 0, 0])


def test_one_euro_removes_jitter_at_rest_and_lags_little_in_motion() -> None:
    rng = np.random.default_rng(0)
    f = OneEuro(min_cutoff_hz=1.0, beta=20.0, d_cutoff_hz=1.0)
    ts = np.arange(0, 4, 1 / 30)
    noisy = rng.normal(0, 0.002, (len(ts), 3))
    out = np.array([f.update(p, t) for p, t in zip(noisy, ts, strict=True)])
    assert out[30:].std() < 0.4 * noisy[30:].std()
    f.reset()
    ramp = np.stack([0.2 * ts, 0 * ts, 0 * ts], axis=1)
    out = np.array([f.update(p, t) for p, t in zip(ramp, ts, strict=True)])
    assert abs(out[-1, 0] - ramp[-1, 0]) < 0.2 * 0.05  # under 50 ms of lag at 0.2 m/s


def test_kalman_predicts_a_constant_velocity_target_forward() -> None:
    f = ConstantVelocityKalman(process_accel_m_s2=2.0, measurement_noise_m=0.002, horizon_s=0.1)
    ts = np.arange(0, 3, 1 / 30)
    v = np.array([0.1, -0.05, 0.02])
    for t in ts:
        out = f.update(v * t, float(t))
    assert np.allclose(f.velocity_m_s, v, atol=1e-3)
    assert np.allclose(out, v * (ts[-1] + 0.1), atol=1e-3)


@pytest.mark.parametrize("smoother", [Passthrough(), Deadband(0.01), OneEuro(1.0, 0.0, 1.0),
                                      ConstantVelocityKalman(2.0, 0.002, 0.05),
                                      AdaptivePredictor(0.5, 100.0, 1.0, 20.0, 0.02, 0.05, 0.08)])
def test_non_finite_input_is_ignored(smoother: object) -> None:
    s = smoother
    s.reset()  # type: ignore[attr-defined]
    s.update(np.array([0.1, 0.2, 0.3]), 0.0)  # type: ignore[attr-defined]
    s.update(np.array([0.1, 0.2, 0.3]), 0.033)  # type: ignore[attr-defined]
    out = s.update(np.array([np.nan, 0.0, 0.0]), 0.066)  # type: ignore[attr-defined]
    assert np.all(np.isfinite(out))
    assert np.allclose(out, [0.1, 0.2, 0.3], atol=1e-6)


FPS_HZ = 30.0
NOISE_M = 0.0005  # a still Kinect v2 fingertip's noise per axis (follow record --scenario still: 0.42-0.51 mm)


def _robust_like(horizon_s: float = 0.0) -> AdaptivePredictor:
    """The adaptive predictor with the robust profile's parameters."""
    return AdaptivePredictor(min_cutoff_hz=0.5, beta=100.0, d_cutoff_hz=1.0, d_beta=20.0, predict_min_speed_m_s=0.02,
                             predict_full_speed_m_s=0.05, horizon_s=horizon_s)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_adaptive_filters_a_still_target_and_never_predicts_its_noise(seed: int) -> None:
    """10 s of a still target with 0.5 mm of noise, predicted 82 ms ahead (robust's 45 ms + a 37 ms arm): the
    output's noise is under 0.45× the input's on every axis (the Kalman filter it replaces amplifies it > 1.3×)."""
    rng = np.random.default_rng(seed)
    ts = np.arange(0.0, 10.0, 1.0 / FPS_HZ)
    noisy = rng.normal(0.0, NOISE_M, (ts.size, 3))
    f = _robust_like(horizon_s=0.082)
    out, gains = [], []
    for p, t in zip(noisy, ts, strict=True):
        out.append(f.update(p, float(t)))
        gains.append(f.prediction_gain(float(np.linalg.norm(f.velocity_m_s))))
    settled, inp = np.array(out)[30:], noisy[30:]
    assert np.all(settled.std(axis=0) <= 0.45 * inp.std(axis=0))
    assert np.all(np.ptp(settled, axis=0) <= 0.5 * np.ptp(inp, axis=0))
    assert max(gains[30:]) == 0.0  # the speed the noise shows stays below predict_min_speed_m_s
    path_mm_s = float(np.sum(np.linalg.norm(np.diff(settled, axis=0), axis=1))) / (ts[-1] - ts[30]) * 1e3
    assert path_mm_s <= 6.0  # the input's own: ≈ 33 mm/s
    k = ConstantVelocityKalman(2.0, 0.002, horizon_s=0.082)
    kalman = np.array([k.update(p, float(t)) for p, t in zip(noisy, ts, strict=True)])[30:]
    assert np.all(kalman.std(axis=0) >= 1.3 * inp.std(axis=0))


@pytest.mark.parametrize("speed_m_s", [0.05, 0.1, 0.25])
@pytest.mark.parametrize("horizon_s", [0.0, 0.082])
def test_adaptive_tracks_a_ramp_without_lag(speed_m_s: float, horizon_s: float) -> None:
    """Once the speed estimate has settled (3 s), a constant-velocity target is output ``horizon_s`` ahead to
    within 1 ms: the low-pass's own lag 1/(2π f_c) is predicted away too."""
    f = _robust_like(horizon_s)
    direction = np.array([0.6, -0.8, 0.0])
    ts = np.arange(0.0, 3.0, 1.0 / FPS_HZ)
    for t in ts:
        out = f.update(direction * speed_m_s * t, float(t))
    lag_s = float(np.dot(direction * speed_m_s * (ts[-1] + horizon_s) - out, direction)) / speed_m_s
    assert abs(lag_s) <= 0.001
    assert np.allclose(f.velocity_m_s, direction * speed_m_s, atol=1e-4)


def test_adaptive_tracks_a_noisy_ramp_within_3_ms() -> None:
    rng = np.random.default_rng(0)
    f = _robust_like()
    ts = np.arange(0.0, 10.0, 1.0 / FPS_HZ)
    truth = np.stack([0.1 * ts, np.zeros_like(ts), np.zeros_like(ts)], axis=1)
    out = np.array([f.update(p + rng.normal(0.0, NOISE_M, 3), float(t)) for p, t in zip(truth, ts, strict=True)])
    lag_s = (truth[30:, 0] - out[30:, 0]) / 0.1
    assert abs(float(np.mean(lag_s))) <= 0.003
    assert float(np.std(out[30:] - truth[30:])) <= NOISE_M  # the noise in motion is not amplified either


def test_adaptive_prediction_gain_fades_in_between_its_speeds() -> None:
    f = _robust_like()
    speeds = np.linspace(0.0, 0.1, 101)
    gains = np.array([f.prediction_gain(float(s)) for s in speeds])
    assert np.all(gains[speeds <= 0.02] == 0.0) and np.all(gains[speeds >= 0.05] == 1.0)
    assert np.all(np.diff(gains) >= 0.0)
    assert f.prediction_gain(0.035) == pytest.approx(0.5)
    step = AdaptivePredictor(0.5, 100.0, 1.0, 0.0, 0.03, 0.03)  # equal speeds: a step at 0.03 m/s
    assert step.prediction_gain(0.0299) == 0.0 and step.prediction_gain(0.03) == 1.0


@pytest.mark.parametrize(("key", "value", "range_text"), [
    ("min_cutoff_hz", "70", "<= 60 Hz"),  # above the Nyquist frequency of the fastest camera rate (120 Hz)
    ("min_cutoff_hz", "0", "> 0"),
    ("d_cutoff_hz", "61", "<= 60 Hz"),
    ("beta", "-1", ">= 0"),
    ("d_beta", "-0.5", ">= 0"),
    ("predict_min_speed_m_s", "-0.01", ">= 0"),
    ("predict_s", "-0.01", ">= 0"),
])
def test_impossible_smoothing_settings_name_the_key_and_range(key: str, value: str, range_text: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_profile("robust", [f"mapping.smoothing.{key}={value}"])
    line = info.value.one_line()
    assert f"mapping.smoothing.{key}" in line and range_text in line


def test_prediction_speeds_in_the_wrong_order_are_a_config_error() -> None:
    with pytest.raises(ConfigError) as info:
        load_profile("robust", ["mapping.smoothing.predict_min_speed_m_s=0.06"])
    line = info.value.one_line()
    assert "mapping.smoothing.predict_full_speed_m_s" in line and "mapping.smoothing.predict_min_speed_m_s" in line


def test_robust_uses_the_adaptive_predictor_without_goal_extrapolation() -> None:
    profile = load_profile("robust")
    assert profile.mapping.smoothing.type == "adaptive"
    assert profile.planner.goal_extrapolation_s == 0.0
