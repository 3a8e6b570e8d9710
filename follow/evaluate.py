"""How well the robot followed: per-axis MAPE (thesis Eq. 4.2), accuracy, RMSE / max / p95 error and lag.

Association is by time stamp, one of two ways (``association``):

- ``interpolate`` (default): the robot trajectory is linearly interpolated at every reference time inside the
  overlap of the two (a 500 Hz TCP log against a 30 Hz reference loses nothing);
- ``nearest``: evo's ``nearest_time`` synchronisation — every pose of the trajectory with fewer poses is paired with
  the pose of the other nearest in time (the earlier one on a tie) when they are at most ``max_diff_s`` apart, so
  the 3-D error statistics equal ``evo_ape`` without alignment (tested on the TUM and ROS files evo ships).

MAPE = 100 % / N · Σ |A_n − F_n| / |A_n| with A the reference and F the robot; accuracy = 100 % − MAPE. MAPE
divides by the reference, so an axis whose reference comes near 0 makes it meaningless: such an axis is reported
with ``mape_pct = None`` and a reason instead of a huge or infinite number.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from follow.errors import RecordingError
from follow.frames import FloatArray

AXES = ("x", "y", "z")
MAPE_MIN_ABS_REFERENCE_M = 0.005
ASSOCIATIONS = ("interpolate", "nearest")
DEFAULT_MAX_DIFF_S = 0.01  # evo's default for nearest-time association


@dataclass(frozen=True)
class Trajectory:
    """Positions over time: ``t_s`` (N,) seconds, increasing; ``p_m`` (N, 3) metres in the robot base frame."""

    t_s: FloatArray
    p_m: FloatArray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64).reshape(-1)
        p = np.asarray(self.p_m, dtype=np.float64).reshape(-1, 3)
        if t.shape[0] != p.shape[0]:
            raise ValueError(f"{t.shape[0]} time stamps for {p.shape[0]} positions")
        keep = np.isfinite(t) & np.all(np.isfinite(p), axis=1)
        t, p = t[keep], p[keep]
        order = np.argsort(t, kind="stable")
        t, p = t[order], p[order]
        unique = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, bool)
        object.__setattr__(self, "t_s", t[unique])
        object.__setattr__(self, "p_m", p[unique])

    def at(self, t_s: FloatArray) -> FloatArray:
        """Linear interpolation at times ``t_s`` (inside the trajectory's span), (M, 3) metres."""
        return np.stack([np.interp(t_s, self.t_s, self.p_m[:, i]) for i in range(3)], axis=-1)

    @property
    def span_s(self) -> tuple[float, float]:
        """First and last time stamp."""
        return (float(self.t_s[0]), float(self.t_s[-1])) if self.t_s.size else (float("nan"), float("nan"))


@dataclass
class AxisScore:
    """Scores of one axis (errors in millimetres)."""

    axis: str
    mape_pct: float | None
    accuracy_pct: float | None
    rmse_mm: float
    max_mm: float
    p95_mm: float
    mean_abs_mm: float
    note: str = ""


@dataclass
class Evaluation:
    """The result of comparing a robot trajectory with its reference."""

    axes: list[AxisScore]
    rmse_3d_mm: float
    samples: int
    overlap_s: tuple[float, float]
    lag_s: float | None
    lag_note: str = ""
    warnings: list[str] = field(default_factory=list)
    error_3d_mm: dict[str, float] = field(default_factory=dict)  # mean, median, std (population), min, max, p95
    association: str = "interpolate"

    def axis(self, name: str) -> AxisScore:
        """The score of axis ``x``, ``y`` or ``z``."""
        return next(a for a in self.axes if a.axis == name)

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {
            "axes": {a.axis: {"mape_pct": a.mape_pct, "accuracy_pct": a.accuracy_pct, "rmse_mm": a.rmse_mm,
                              "max_mm": a.max_mm, "p95_mm": a.p95_mm, "mean_abs_mm": a.mean_abs_mm, "note": a.note}
                     for a in self.axes},
            "rmse_3d_mm": self.rmse_3d_mm, "error_3d_mm": dict(self.error_3d_mm), "samples": self.samples,
            "association": self.association, "overlap_s": list(self.overlap_s),
            "lag_s": self.lag_s, "lag_note": self.lag_note, "warnings": self.warnings,
        }


@dataclass(frozen=True)
class JointSmoothness:
    """Peak joint acceleration and jerk of a joint trajectory (finite differences on its own time stamps)."""

    peak_accel_rad_s2: float
    p99_jerk_rad_s3: float
    peak_speed_rad_s: float

    def to_dict(self) -> dict[str, float]:
        """Plain data for ``--json``."""
        return {"peak_accel_rad_s2": self.peak_accel_rad_s2, "p99_jerk_rad_s3": self.p99_jerk_rad_s3,
                "peak_speed_rad_s": self.peak_speed_rad_s}


def joint_smoothness(t_s: FloatArray, q_rad: FloatArray) -> JointSmoothness | None:
    """Peak |q̇| (rad/s), peak |q̈| (rad/s²) and p99 |q⃛| (rad/s³) over all joints; None with fewer than 4 samples."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    q = np.asarray(q_rad, dtype=np.float64).reshape(t.size, -1)
    keep = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, bool)
    t, q = t[keep], q[keep]
    if t.size < 4:
        return None
    qd = np.diff(q, axis=0) / np.diff(t)[:, None]
    tm = 0.5 * (t[1:] + t[:-1])
    qdd = np.diff(qd, axis=0) / np.diff(tm)[:, None]
    tmm = 0.5 * (tm[1:] + tm[:-1])
    qddd = np.diff(qdd, axis=0) / np.diff(tmm)[:, None]
    return JointSmoothness(float(np.max(np.abs(qdd))), float(np.percentile(np.abs(qddd), 99)),
                           float(np.max(np.abs(qd))))


def mape_pct(reference: FloatArray, robot: FloatArray) -> float:
    """Mean absolute percentage error of one axis, % (thesis Eq. 4.2)."""
    a = np.asarray(reference, dtype=np.float64)
    f = np.asarray(robot, dtype=np.float64)
    return float(100.0 * np.mean(np.abs(a - f) / np.abs(a)))


def overlap(reference: Trajectory, robot: Trajectory) -> tuple[float, float]:
    """The time interval both trajectories cover (s); raises RecordingError when they do not overlap."""
    if reference.t_s.size < 2 or robot.t_s.size < 2:
        raise RecordingError(f"too few samples to evaluate (reference {reference.t_s.size}, robot {robot.t_s.size})",
                             "check that the run recorded /follow/tcp_pose and the reference has at least 2 rows")
    lo = max(reference.span_s[0], robot.span_s[0])
    hi = min(reference.span_s[1], robot.span_s[1])
    if hi <= lo:
        raise RecordingError(
            f"reference ({reference.span_s[0]:.3f}–{reference.span_s[1]:.3f} s) and robot "
            f"({robot.span_s[0]:.3f}–{robot.span_s[1]:.3f} s) do not overlap in time",
            "both must be stamped in the recording's clock; evaluate the run made from this recording")
    return lo, hi


def estimate_lag_s(reference: Trajectory, robot: Trajectory, max_lag_s: float = 1.0,
                   step_s: float = 0.001) -> tuple[float | None, str]:
    """Delay τ (s) minimising the RMS distance between ref(t) and robot(t + τ); positive = robot behind.

    Returns (None, reason) when the reference hardly moves (no motion to align).
    """
    lo, hi = overlap(reference, robot)
    t = reference.t_s[(reference.t_s >= lo) & (reference.t_s <= hi)]
    ref = reference.at(t)
    if float(np.max(np.ptp(ref, axis=0))) < 0.005:
        return None, "reference moves < 5 mm: lag undefined"
    taus = np.arange(-max_lag_s, max_lag_s + step_s / 2, step_s)
    costs = np.full(taus.shape, np.inf)
    for i, tau in enumerate(taus):
        shifted = t + tau
        ok = (shifted >= robot.span_s[0]) & (shifted <= robot.span_s[1])
        if np.count_nonzero(ok) < max(10, t.size // 2):
            continue
        d = robot.at(shifted[ok]) - ref[ok]
        costs[i] = float(np.mean(np.sum(d * d, axis=1)))
    if not np.any(np.isfinite(costs)):
        return None, "too little overlap to estimate the lag"
    k = int(np.argmin(costs))
    best = float(taus[k])
    if 0 < k < len(taus) - 1 and np.all(np.isfinite(costs[k - 1:k + 2])):
        c0, c1, c2 = costs[k - 1], costs[k], costs[k + 1]
        denom = c0 - 2 * c1 + c2
        if denom > 0:
            best += float(0.5 * (c0 - c2) / denom) * step_s
    note = "at the search limit: the true lag may be larger" if k in (0, len(taus) - 1) else ""
    return best, note


def nearest_pairs(reference: Trajectory, robot: Trajectory, max_diff_s: float = DEFAULT_MAX_DIFF_S
                  ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices (reference, robot) of evo's nearest-time pairs: each pose of the shorter trajectory with the nearest
    pose in time of the longer one (the earlier on a tie), kept when at most ``max_diff_s`` apart."""
    robot_longer = robot.t_s.size > reference.t_s.size
    short, long = (reference.t_s, robot.t_s) if robot_longer else (robot.t_s, reference.t_s)
    right = np.clip(np.searchsorted(long, short), 0, long.size - 1)
    left = np.clip(right - 1, 0, long.size - 1)
    d_left, d_right = np.abs(long[left] - short), np.abs(long[right] - short)
    nearest = np.where(d_left <= d_right, left, right)
    keep = np.minimum(d_left, d_right) <= max_diff_s
    i_short, i_long = np.flatnonzero(keep), nearest[keep]
    return (i_short, i_long) if robot_longer else (i_long, i_short)


def _associated(reference: Trajectory, robot: Trajectory, association: str, max_diff_s: float
                ) -> tuple[FloatArray, FloatArray, FloatArray, list[str]]:
    """Times (s), reference and robot positions (m) of the associated samples, and what was left out."""
    lo, hi = overlap(reference, robot)
    if association == "interpolate":
        inside = (reference.t_s >= lo) & (reference.t_s <= hi)
        left_out = reference.t_s.size - int(inside.sum())
        notes = [f"{left_out} reference samples lie outside the run and were ignored"] if left_out else []
        t = reference.t_s[inside]
        return t, reference.p_m[inside], robot.at(t), notes
    if association == "nearest":
        i_ref, i_robot = nearest_pairs(reference, robot, max_diff_s)
        if i_ref.size < 2:
            raise RecordingError(f"only {i_ref.size} pose pairs lie within {max_diff_s:g} s of each other",
                                 "raise --max-diff, or use --associate interpolate")
        fewer = min(reference.t_s.size, robot.t_s.size)
        notes = ([f"{fewer - i_ref.size} of the {fewer} poses of the sparser trajectory have no partner within "
                  f"{max_diff_s:g} s"] if i_ref.size < fewer else [])
        return reference.t_s[i_ref], reference.p_m[i_ref], robot.p_m[i_robot], notes
    raise ValueError(f"association {association!r} is unknown: use one of {', '.join(ASSOCIATIONS)}")


def evaluate(reference: Trajectory, robot: Trajectory, max_lag_s: float = 1.0, *, association: str = "interpolate",
             max_diff_s: float = DEFAULT_MAX_DIFF_S) -> Evaluation:
    """Score ``robot`` against ``reference`` (both in the robot base frame, metres, the same clock).

    ``association``: "interpolate" or "nearest" (evo's, within ``max_diff_s`` s); see the module docstring. The lag
    is estimated on the interpolated trajectories either way.
    """
    lo, hi = overlap(reference, robot)
    t, a, f, warnings = _associated(reference, robot, association, max_diff_s)
    err_mm = np.abs(a - f) * 1000.0
    axes = []
    for i, name in enumerate(AXES):
        e = err_mm[:, i]
        min_abs = float(np.min(np.abs(a[:, i])))
        if min_abs < MAPE_MIN_ABS_REFERENCE_M:
            m, acc = None, None
            note = (f"reference comes within {min_abs * 1000:.1f} mm of 0 on {name}: MAPE is undefined "
                    f"(it divides by the reference); use RMSE")
            warnings.append(note)
        else:
            m = mape_pct(a[:, i], f[:, i])
            acc, note = 100.0 - m, ""
        axes.append(AxisScore(name, m, acc, float(np.sqrt(np.mean(e * e))), float(np.max(e)),
                              float(np.percentile(e, 95)), float(np.mean(e)), note))
    rmse_3d = float(np.sqrt(np.mean(np.sum(err_mm * err_mm, axis=1))))
    dist_mm = np.linalg.norm(err_mm, axis=1)
    stats = {"mean": float(np.mean(dist_mm)), "median": float(np.median(dist_mm)), "std": float(np.std(dist_mm)),
             "min": float(np.min(dist_mm)), "max": float(np.max(dist_mm)), "p95": float(np.percentile(dist_mm, 95))}
    lag, lag_note = estimate_lag_s(reference, robot, max_lag_s)
    return Evaluation(axes, rmse_3d, int(t.size), (lo, hi), lag, lag_note, warnings, stats, association)


def peak_speed_m_s(trajectory: Trajectory) -> float | None:
    """The highest speed (m/s) between consecutive samples of ``trajectory`` (the chord over each interval); None
    with fewer than two samples. For a run, report :func:`follow.formats.trajectories.run_peak_tcp_speed_m_s` instead (the
    arm's own ``|J q̇|``; host-stamped poses of a live run make chords look faster than the arm moved)."""
    if len(trajectory.t_s) < 2:
        return None
    dt = np.diff(trajectory.t_s)
    step = np.linalg.norm(np.diff(trajectory.p_m, axis=0), axis=1)
    ok = dt > 0
    if not ok.any():
        return None
    return float(np.max(step[ok] / dt[ok]))
