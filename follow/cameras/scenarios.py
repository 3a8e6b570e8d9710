"""Scripted fingertip motions for the synthetic camera (ground truth, camera optical frame, metres).

Every scenario starts with the fingertip still at :data:`TIP_HOME_M` and moves it smoothly: min-jerk segments
(``10s³ − 15s⁴ + 6s⁵``, zero velocity and acceleration at both ends) with still pauses between them, or, for
``lissajous``, a continuous three-axis curve faded in by a cosine ramp. Amplitudes are 0.10–0.12 m per axis and the
peak speed stays below 0.15 m/s, well under the robot's 0.25 m/s TCP cap. Past its script a scenario holds its last
position, so any ``duration_s`` is valid.

- ``thesis-xyz`` (24 s): like the thesis' pendant program — X out and back, then Y, then Z. The camera-frame
  excursions are (+X, +Y, −Z), i.e. +0.12 m along robot X, Z and Y under the default thesis axis map.
- ``lissajous`` (30 s): 0.10 / 0.15 / 0.07 Hz on X / Y / Z, amplitudes 0.10 / 0.08 / 0.10 m.
- ``steps`` (30 s): min-jerk steps between fixed offsets, each segment's duration sized to its length.
- ``still`` (10 s): motionless; only the sensor noise changes between frames.
- ``teleport`` (20 s): the fingertip jumps between fixed offsets 12–27 cm apart (held 2.5 s each), as when the
  tracked tip is lost and found elsewhere: the robot must cross each jump without outrunning its TCP speed cap.

All functions are pure and vectorised over time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from follow.errors import ConfigError

FloatArray = NDArray[np.float64]

#: Fingertip position at t = 0 in every scenario (camera optical frame, m): in front of the person, ~1.05 m away.
TIP_HOME_M: tuple[float, float, float] = (0.02, 0.03, 1.05)

#: Peak speed every step segment is sized for (m/s).
_STEP_PEAK_SPEED_M_S = 0.12
#: Peak speed of a min-jerk segment is this factor times distance / duration.
_MIN_JERK_PEAK = 1.875


def _min_jerk(s: FloatArray) -> FloatArray:
    """Min-jerk profile on normalised time ``s`` (clipped to [0, 1]) → fraction of the way, 0..1."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class _Segment:
    """One min-jerk move from ``start_m`` to ``end_m`` (offsets from home) during [t0_s, t0_s + duration_s]."""

    t0_s: float
    duration_s: float
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]


def _piecewise(segments: list[_Segment]) -> Callable[[FloatArray], FloatArray]:
    """Offset function (N,) s → (N, 3) m of a script of min-jerk segments; still before, between and after them."""
    starts = np.array([s.start_m for s in segments], dtype=np.float64)
    ends = np.array([s.end_m for s in segments], dtype=np.float64)
    t0 = np.array([s.t0_s for s in segments], dtype=np.float64)
    dur = np.array([s.duration_s for s in segments], dtype=np.float64)

    def offset(t_s: FloatArray) -> FloatArray:
        # The segment in force at t is the last one that has started (holding its end after it finishes).
        k = np.searchsorted(t0, t_s, side="right") - 1
        before = k < 0
        kk = np.clip(k, 0, len(segments) - 1)
        frac = _min_jerk((t_s - t0[kk]) / dur[kk])[:, None]
        out = starts[kk] + frac * (ends[kk] - starts[kk])
        out[before] = starts[0]
        return out

    return offset


def _script(moves: list[tuple[float, float, float]], t_first_s: float, pause_s: float,
            min_duration_s: float) -> tuple[list[_Segment], float]:
    """Chain moves to successive offsets (from zero), each sized to the peak speed, with pauses; returns the end."""
    segments: list[_Segment] = []
    t = t_first_s
    here = (0.0, 0.0, 0.0)
    for target in moves:
        dist_m = float(np.linalg.norm(np.subtract(target, here)))
        duration_s = max(min_duration_s, _MIN_JERK_PEAK * dist_m / _STEP_PEAK_SPEED_M_S)
        segments.append(_Segment(t, duration_s, here, target))
        t += duration_s + pause_s
        here = target
    return segments, t


def _thesis_xyz() -> Callable[[FloatArray], FloatArray]:
    a = 0.12
    moves: list[tuple[float, float, float]] = [
        (a, 0.0, 0.0), (0.0, 0.0, 0.0),
        (0.0, a, 0.0), (0.0, 0.0, 0.0),
        (0.0, 0.0, -a), (0.0, 0.0, 0.0),
    ]
    segments = [_Segment(1.5 + 3.5 * i, 2.5, (0.0, 0.0, 0.0) if i % 2 == 0 else moves[i - 1], m)
                for i, m in enumerate(moves)]
    return _piecewise(segments)


def _steps() -> Callable[[FloatArray], FloatArray]:
    moves: list[tuple[float, float, float]] = [
        (0.10, 0.0, 0.0), (0.10, 0.08, 0.0), (-0.05, 0.08, -0.10), (-0.10, -0.08, -0.05),
        (0.0, -0.10, 0.10), (0.08, 0.05, 0.05), (0.0, 0.0, 0.0),
    ]
    segments, _ = _script(moves, t_first_s=1.5, pause_s=1.5, min_duration_s=1.2)
    return _piecewise(segments)


def _teleport() -> Callable[[FloatArray], FloatArray]:
    jumps = np.array([(0.0, 0.0, 0.0), (0.12, 0.0, 0.0), (-0.05, 0.10, 0.0), (-0.05, -0.08, -0.10),
                      (0.10, 0.05, 0.08), (0.0, -0.10, 0.05), (0.08, 0.08, -0.08), (0.0, 0.0, 0.0)])
    hold_s = 2.5

    def offset(t_s: FloatArray) -> FloatArray:
        index = np.clip((np.asarray(t_s) // hold_s).astype(np.int64), 0, len(jumps) - 1)
        out: FloatArray = jumps[index]
        return out

    return offset


def _lissajous() -> Callable[[FloatArray], FloatArray]:
    freq_hz = np.array([0.10, 0.15, 0.07])
    amp_m = np.array([0.10, 0.08, 0.10])
    t_start_s, ramp_s = 1.0, 3.0

    def offset(t_s: FloatArray) -> FloatArray:
        tau = np.maximum(t_s - t_start_s, 0.0)
        fade = 0.5 * (1.0 - np.cos(np.pi * np.clip(tau / ramp_s, 0.0, 1.0)))
        out: FloatArray = fade[:, None] * amp_m * np.sin(2.0 * np.pi * freq_hz * tau[:, None])
        return out

    return offset


def _still() -> Callable[[FloatArray], FloatArray]:
    def offset(t_s: FloatArray) -> FloatArray:
        return np.zeros((t_s.shape[0], 3))

    return offset


@dataclass(frozen=True)
class Scenario:
    """A scripted fingertip motion.

    Attributes:
        name: the profile's ``camera.scenario`` value.
        default_duration_s: stream length when ``camera.duration_s`` is null (s).
        description: one line for humans.
    """

    name: str
    default_duration_s: float
    description: str
    _offset: Callable[[FloatArray], FloatArray]

    def tip_m(self, t_s: ArrayLike) -> FloatArray:
        """Ground-truth fingertip at times ``t_s`` (s, scalar or (N,)) → (N, 3) camera optical frame (m)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64)).reshape(-1)
        return np.asarray(TIP_HOME_M, dtype=np.float64) + self._offset(t)


SCENARIOS: dict[str, Scenario] = {
    "thesis-xyz": Scenario("thesis-xyz", 24.0, "X out and back, then Y, then Z (the thesis' pendant program)",
                           _thesis_xyz()),
    "lissajous": Scenario("lissajous", 30.0, "continuous 3-axis Lissajous curve", _lissajous()),
    "steps": Scenario("steps", 30.0, "min-jerk steps between fixed points with pauses", _steps()),
    "teleport": Scenario("teleport", 20.0, "instant jumps of 12-27 cm between fixed points, 2.5 s apart", _teleport()),
    "still": Scenario("still", 10.0, "motionless fingertip (sensor noise only)", _still()),
}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; :class:`ConfigError` naming the valid ones otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"camera.scenario: no scenario named {name!r}",
                          f"use one of {', '.join(map(repr, SCENARIOS))}") from None


def fingertip_m(scenario: str, t_s: ArrayLike) -> FloatArray:
    """Vectorised ground truth: fingertip of ``scenario`` at times ``t_s`` (s) → (N, 3) optical frame (m)."""
    return get_scenario(scenario).tip_m(t_s)


#: The default (thesis) axis map, Δp_robot = M · Δp_camera (section 4.1.1).
THESIS_AXIS_MAP: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))


def reference_m(scenario: str, t_s: ArrayLike, tcp_start_m: ArrayLike,
                axis_map: ArrayLike = THESIS_AXIS_MAP) -> FloatArray:
    """The reference TCP trajectory a perfect follower would trace: ``tcp_start + M · (tip(t) − tip(0))``.

    Args:
        scenario: scenario name.
        t_s: times (s), scalar or (N,).
        tcp_start_m: the robot's start TCP position (3,), robot base frame (m).
        axis_map: 3×3 camera → robot rotation M (default: the thesis map).

    Returns:
        (N, 3) positions in the robot base frame (m).
    """
    sc = get_scenario(scenario)
    m = np.asarray(axis_map, dtype=np.float64).reshape(3, 3)
    delta = sc.tip_m(t_s) - sc.tip_m(0.0)
    out: FloatArray = np.asarray(tcp_start_m, dtype=np.float64).reshape(1, 3) + delta @ m.T
    return out
