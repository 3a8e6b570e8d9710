"""Target smoothers: deadband, One Euro, constant-velocity Kalman with latency prediction."""

from __future__ import annotations

import numpy as np
import pytest

from follow.profile import SmoothingConfig
from follow.smoothing import ConstantVelocityKalman, Deadband, OneEuro, Passthrough, make_smoother


def test_factory_builds_each_type() -> None:
    assert isinstance(make_smoother(SmoothingConfig(type="none")), Passthrough)
    assert isinstance(make_smoother(SmoothingConfig(type="one_euro")), OneEuro)
    k = make_smoother(SmoothingConfig(type="kalman", predict_s=0.01), latency_s=0.05)
    assert isinstance(k, ConstantVelocityKalman)
    assert k.horizon_s == pytest.approx(0.06)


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
                                      ConstantVelocityKalman(2.0, 0.002, 0.05)])
def test_non_finite_input_is_ignored(smoother: object) -> None:
    s = smoother
    s.reset()  # type: ignore[attr-defined]
    s.update(np.array([0.1, 0.2, 0.3]), 0.0)  # type: ignore[attr-defined]
    s.update(np.array([0.1, 0.2, 0.3]), 0.033)  # type: ignore[attr-defined]
    out = s.update(np.array([np.nan, 0.0, 0.0]), 0.066)  # type: ignore[attr-defined]
    assert np.all(np.isfinite(out))
    assert np.allclose(out, [0.1, 0.2, 0.3], atol=1e-6)
