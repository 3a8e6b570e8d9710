"""Target smoothing before planning: none, the thesis' deadband, a One Euro filter, a constant-velocity Kalman filter,
and the speed-adaptive predictor (a One Euro low-pass whose prediction fades in with speed: ``robust``'s).

Every smoother takes target positions (3,) in metres stamped in seconds and returns the smoothed position (3,).
A non-finite input is ignored (the last estimate is returned; before any, the input itself). Pure: numpy only.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from follow.errors import ConfigError
from follow.frames import FloatArray
from follow.profile import SmoothingConfig


@runtime_checkable
class Smoother(Protocol):
    """Filters a stream of target positions (m) stamped in seconds."""

    def reset(self) -> None:
        """Forget the history."""
        ...

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """The smoothed position (3,), m, after the measurement ``p_m`` (3,) at ``t_s``."""
        ...


def _vec(p_m: FloatArray) -> FloatArray:
    return np.asarray(p_m, dtype=np.float64).reshape(3)


def low_pass_gain(cutoff_hz: FloatArray | float, dt_s: float) -> FloatArray:
    """The gain ``α = 1 / (1 + τ / Δt)``, ``τ = 1 / (2π f_c)``, of a first-order low-pass with cutoff ``cutoff_hz``
    (Hz, scalar or per axis) at frame interval ``dt_s`` (s): each output moves ``α`` of the way to its input."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return 1.0 / (1.0 + tau / dt_s)  # type: ignore[no-any-return]


class Passthrough:
    """No smoothing: returns its input (the last finite one for a non-finite input)."""

    def __init__(self) -> None:
        self._last: FloatArray | None = None

    def reset(self) -> None:
        """Forget the last value."""
        self._last = None

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """``p_m`` itself, m."""
        p = _vec(p_m)
        if np.all(np.isfinite(p)):
            self._last = p.copy()
        return p.copy() if self._last is None else self._last.copy()


class Deadband:
    """The thesis' deadband: the output moves to the input only when it is ``deadband_m`` or more away from it."""

    def __init__(self, deadband_m: float) -> None:
        if not deadband_m >= 0.0:
            raise ConfigError(f"deadband {deadband_m!r} m must be ≥ 0", "use e.g. 0.01 (the thesis' 1 cm)")
        self.deadband_m = deadband_m
        self._held: FloatArray | None = None

    def reset(self) -> None:
        """Forget the held value."""
        self._held = None

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """The held position, m: replaced by ``p_m`` when it moved at least ``deadband_m`` from it."""
        p = _vec(p_m)
        if np.all(np.isfinite(p)) and (self._held is None or float(np.linalg.norm(p - self._held)) >= self.deadband_m):
            self._held = p.copy()
        return p.copy() if self._held is None else self._held.copy()


class OneEuro:
    """One Euro filter (Casiez, Roussel & Vogel 2012) per axis.

    A first-order low-pass whose cutoff rises with speed: ``f_c = min_cutoff_hz + beta · |ẋ̂|``; the speed ``ẋ̂`` is
    itself low-passed at ``d_cutoff_hz``. Low ``min_cutoff_hz`` removes jitter at rest, ``beta`` removes lag in motion.
    """

    def __init__(self, min_cutoff_hz: float, beta: float, d_cutoff_hz: float) -> None:
        self.min_cutoff_hz = min_cutoff_hz
        self.beta = beta
        self.d_cutoff_hz = d_cutoff_hz
        self._x: FloatArray | None = None
        self._dx = np.zeros(3)
        self._t_s = 0.0

    def reset(self) -> None:
        """Forget the state."""
        self._x = None
        self._dx = np.zeros(3)

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """The filtered position, m."""
        p = _vec(p_m)
        if not np.all(np.isfinite(p)):
            return p.copy() if self._x is None else self._x.copy()
        if self._x is None:
            self._x, self._t_s = p.copy(), t_s
            return p.copy()
        dt = t_s - self._t_s
        if not dt > 0.0:
            return self._x.copy()
        dx = (p - self._x) / dt
        a_d = low_pass_gain(self.d_cutoff_hz, dt)
        self._dx = self._dx + a_d * (dx - self._dx)
        a = low_pass_gain(self.min_cutoff_hz + self.beta * np.abs(self._dx), dt)
        self._x = self._x + a * (p - self._x)
        self._t_s = t_s
        return self._x.copy()


class ConstantVelocityKalman:
    """Constant-velocity Kalman filter per axis, predicting its output ``horizon_s`` ahead.

    State (position, velocity); process noise is a piecewise-constant white acceleration of standard deviation
    ``process_accel_m_s2``; measurements are positions with noise ``measurement_noise_m``. The output is the
    filtered position plus velocity × ``horizon_s`` (the pipeline's latency: the target's position *now*).
    """

    def __init__(self, process_accel_m_s2: float, measurement_noise_m: float, horizon_s: float = 0.0) -> None:
        self.sigma_a = process_accel_m_s2
        self.r_m2 = measurement_noise_m**2
        self.horizon_s = horizon_s
        self.reset()

    def reset(self) -> None:
        """Forget the state."""
        self._x: FloatArray | None = None  # (3,) positions
        self._v = np.zeros(3)
        # covariance per axis, shared across axes (same model, same measurement times): [[pp, pv], [pv, vv]]
        self._P = np.array([[self.r_m2, 0.0], [0.0, 1.0]])
        self._t_s = 0.0

    @property
    def velocity_m_s(self) -> FloatArray:
        """The estimated target velocity (3,), m/s."""
        return self._v.copy()

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """The filtered position predicted ``horizon_s`` ahead, m."""
        p = _vec(p_m)
        if not np.all(np.isfinite(p)):
            return p.copy() if self._x is None else self._x + self._v * self.horizon_s
        if self._x is None:
            self._x, self._t_s = p.copy(), t_s
            return p.copy()
        dt = t_s - self._t_s
        if dt > 0.0:
            F = np.array([[1.0, dt], [0.0, 1.0]])
            G = np.array([0.5 * dt * dt, dt])
            self._x = self._x + self._v * dt
            self._P = F @ self._P @ F.T + np.outer(G, G) * self.sigma_a**2
            self._t_s = t_s
        S = self._P[0, 0] + self.r_m2
        K = self._P[:, 0] / S
        innovation = p - self._x
        self._x = self._x + K[0] * innovation
        self._v = self._v + K[1] * innovation
        self._P = self._P - np.outer(K, self._P[0, :])
        predicted: FloatArray = self._x + self._v * self.horizon_s
        return predicted


def _fade(x: float) -> float:
    """Smoothstep: 0 for ``x`` ≤ 0, 1 for ``x`` ≥ 1, C¹ in between."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class AdaptivePredictor:
    """A speed-adaptive low-pass with a speed-gated prediction: the One Euro idea applied to the prediction too.

    Per frame, with ``s`` the target's estimated 3-D speed (m/s):

    - velocity ``v̂`` (3,): the frame-to-frame velocity of the input, low-passed at ``d_cutoff_hz + d_beta · s``
      (slow, hence quiet, at rest; fast enough in motion to follow the hand's accelerations);
    - position ``x̂`` (3,): the input low-passed at ``f_c = min_cutoff_hz + beta · s`` (the 1€ position filter, on
      the 3-D speed instead of each axis' own, so every axis opens at once);
    - output ``x̂ + g(s) · v̂ · (τ_c + horizon_s)``: the filter's own ramp lag ``τ_c = 1 / (2π f_c)`` and the
      pipeline's latency ``horizon_s`` predicted away, with a gain ``g`` that fades in (smoothstep) from 0 at
      ``predict_min_speed_m_s`` to 1 at ``predict_full_speed_m_s`` — above the speed the noise alone shows, so a
      still target's noise is filtered, never extrapolated.

    ``s = |v̂|``: the previous frame's for the velocity's own cutoff, this frame's for the position's cutoff and the
    gain. A first-order low-pass with cutoff ``f`` (Hz) at frame interval ``Δt`` (s) has the gain
    ``α = 1 / (1 + 1 / (2π f Δt))``; on a ramp it lags ``1 / (2π f)`` s, which the prediction adds back.
    """

    def __init__(self, min_cutoff_hz: float, beta: float, d_cutoff_hz: float, d_beta: float,
                 predict_min_speed_m_s: float, predict_full_speed_m_s: float, horizon_s: float = 0.0) -> None:
        self.min_cutoff_hz = min_cutoff_hz
        self.beta = beta
        self.d_cutoff_hz = d_cutoff_hz
        self.d_beta = d_beta
        self.predict_min_speed_m_s = predict_min_speed_m_s
        self.predict_full_speed_m_s = predict_full_speed_m_s
        self.horizon_s = horizon_s
        self.reset()

    def reset(self) -> None:
        """Forget the state."""
        self._x: FloatArray | None = None
        self._last = np.zeros(3)
        self._v = np.zeros(3)
        self._t_s = 0.0
        self._out = np.zeros(3)

    @property
    def velocity_m_s(self) -> FloatArray:
        """The estimated target velocity (3,), m/s."""
        return self._v.copy()

    def prediction_gain(self, speed_m_s: float) -> float:
        """The prediction's gain ``g`` (0..1) at ``speed_m_s``."""
        span = self.predict_full_speed_m_s - self.predict_min_speed_m_s
        if span <= 0.0:
            return 1.0 if speed_m_s >= self.predict_full_speed_m_s else 0.0
        return _fade((speed_m_s - self.predict_min_speed_m_s) / span)

    def update(self, p_m: FloatArray, t_s: float) -> FloatArray:
        """The filtered position, predicted ``horizon_s`` ahead once the target moves, m."""
        p = _vec(p_m)
        if not np.all(np.isfinite(p)):
            return p.copy() if self._x is None else self._out.copy()
        if self._x is None:
            self._x, self._last, self._t_s, self._out = p.copy(), p.copy(), t_s, p.copy()
            return p.copy()
        dt = t_s - self._t_s
        if not dt > 0.0:
            return self._out.copy()
        speed = float(np.linalg.norm(self._v))
        a_v = float(low_pass_gain(self.d_cutoff_hz + self.d_beta * speed, dt))
        self._v = self._v + a_v * ((p - self._last) / dt - self._v)
        speed = float(np.linalg.norm(self._v))
        cutoff_hz = self.min_cutoff_hz + self.beta * speed
        self._x = self._x + float(low_pass_gain(cutoff_hz, dt)) * (p - self._x)
        lead_s = 1.0 / (2.0 * math.pi * cutoff_hz) + self.horizon_s
        self._out = self._x + self.prediction_gain(speed) * lead_s * self._v
        self._last, self._t_s = p.copy(), t_s
        return self._out.copy()


def make_smoother(config: SmoothingConfig, latency_s: float = 0.0) -> Smoother:
    """The smoother ``config.type`` names.

    Args:
        config: the profile's ``mapping.smoothing`` section.
        latency_s: the pipeline's measured latency (frame stamp → goal out), s. The Kalman filter predicts its
            output ``latency_s + config.predict_s`` ahead; the other smoothers ignore it.
    """
    if config.type == "none":
        return Passthrough()
    if config.type == "one_euro":
        return OneEuro(config.min_cutoff_hz, config.beta, config.d_cutoff_hz)
    if config.type == "kalman":
        return ConstantVelocityKalman(config.process_accel_m_s2, config.measurement_noise_m,
                                      max(0.0, latency_s) + config.predict_s)
    if config.type == "adaptive":
        return AdaptivePredictor(config.min_cutoff_hz, config.beta, config.d_cutoff_hz, config.d_beta,
                                 config.predict_min_speed_m_s, config.predict_full_speed_m_s,
                                 max(0.0, latency_s) + config.predict_s)
    raise ConfigError(f"mapping.smoothing.type: unknown smoother {config.type!r}",
                      "use none, one_euro, kalman or adaptive")
