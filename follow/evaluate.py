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

MAPE cannot see what a person sees, so three more measures stand beside it:

- **stillness** (:func:`stillness`): where the reference rests (< 1 mm/s, after 0.5 s of settling), the arm's
  measured TCP path per second, peak-to-peak and std per axis (mm);
- **target jumps** (:func:`target_jumps`): the run's target hopping between fingertips, seen as a large second
  difference between consecutive frames (> 50 mm), which fast motion does not make;
- **hand presence** (:func:`hand_presence`): a reference's "no hand in view" frames (CSV rows of ``nan``) are left
  out of every figure above; the run's targets in them (the body behind, furniture) are counted, and so is the
  fraction of frames with a hand that got a target.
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
REST_SPEED_M_S = 0.001  # the reference rests below this speed
SETTLE_S = 0.5  # the start of a rest window left to the arm's settling
JUMP_THRESHOLD_M = 0.05  # a target's second difference above this is a hop
JUMP_GAP_FACTOR = 1.5  # a time gap above this × the median breaks a chain of frames


def _no_times() -> FloatArray:
    return np.zeros(0, dtype=np.float64)


@dataclass(frozen=True)
class Trajectory:
    """Positions over time: ``t_s`` (N,) seconds, increasing; ``p_m`` (N, 3) metres (the robot base frame for a
    reference or a TCP, the camera frame for a run's targets).

    Rows with a non-finite time or position are dropped. ``no_hand_t_s`` (M,) s, increasing: the times of a
    reference's "no hand in view" frames (its CSV rows whose x, y, z are ``nan``), kept apart so that evaluation can
    tell a gap in the reference from the end of it; empty for every other trajectory.
    """

    t_s: FloatArray
    p_m: FloatArray
    no_hand_t_s: FloatArray = field(default_factory=_no_times)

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
        gaps = np.asarray(self.no_hand_t_s, dtype=np.float64).reshape(-1)
        object.__setattr__(self, "no_hand_t_s", np.unique(gaps[np.isfinite(gaps)]))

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
    stillness: Stillness | None = None  # the arm at the reference's rest; None: no rest window
    target_jumps: TargetJumps | None = None  # None: no target stream given
    hand: HandPresence | None = None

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
            "stillness": self.stillness.to_dict() if self.stillness else None,
            "target_jumps": self.target_jumps.to_dict() if self.target_jumps else None,
        } | (self.hand or HandPresence(0, None, None)).to_dict()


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
    if reference.t_s.size < 2 and reference.no_hand_t_s.size:
        raise RecordingError(f"the reference has {reference.t_s.size} frame(s) with a hand in view and "
                             f"{reference.no_hand_t_s.size} without: nothing to score the arm against",
                             "record a session in which the hand is in view (its no-hand frames are the rows of nan)")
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
    no_hand = reference.no_hand_t_s.size
    notes = [f"{no_hand} reference frames have no hand in view and were left out"] if no_hand else []
    if association == "interpolate":
        inside = (reference.t_s >= lo) & (reference.t_s <= hi)
        left_out = reference.t_s.size - int(inside.sum())
        notes += [f"{left_out} reference samples lie outside the run and were ignored"] if left_out else []
        t = reference.t_s[inside]
        return t, reference.p_m[inside], robot.at(t), notes
    if association == "nearest":
        i_ref, i_robot = nearest_pairs(reference, robot, max_diff_s)
        if no_hand:  # a robot pose next to a "no hand" frame has no reference to be paired with
            keep = between_hand_frames(reference, robot.t_s[i_robot])
            i_ref, i_robot = i_ref[keep], i_robot[keep]
        if i_ref.size < 2:
            raise RecordingError(f"only {i_ref.size} pose pairs lie within {max_diff_s:g} s of each other",
                                 "raise --max-diff, or use --associate interpolate")
        fewer = min(reference.t_s.size, robot.t_s.size)
        notes += ([f"{fewer - i_ref.size} of the {fewer} poses of the sparser trajectory have no partner within "
                  f"{max_diff_s:g} s"] if i_ref.size < fewer else [])
        return reference.t_s[i_ref], reference.p_m[i_ref], robot.p_m[i_robot], notes
    raise ValueError(f"association {association!r} is unknown: use one of {', '.join(ASSOCIATIONS)}")


def evaluate(reference: Trajectory, robot: Trajectory, max_lag_s: float = 1.0, *, association: str = "interpolate",
             max_diff_s: float = DEFAULT_MAX_DIFF_S, targets: Trajectory | None = None,
             jump_threshold_m: float = JUMP_THRESHOLD_M) -> Evaluation:
    """Score ``robot`` against ``reference`` (both in the robot base frame, metres, the same clock).

    ``association``: "interpolate" or "nearest" (evo's, within ``max_diff_s`` s); see the module docstring. The lag
    is estimated on the interpolated trajectories either way. The reference's "no hand" frames take no part in
    the accuracy, errors or lag. Beside them: the arm's :func:`stillness` at the reference's rest and, with the
    run's ``targets`` (camera frame, m), their :func:`target_jumps` (above ``jump_threshold_m``) and
    :func:`hand_presence`.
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
    return Evaluation(axes, rmse_3d, int(t.size), (lo, hi), lag, lag_note, warnings, stats, association,
                      stillness=stillness(reference, robot),
                      target_jumps=target_jumps(targets, jump_threshold_m) if targets is not None else None,
                      hand=hand_presence(reference, targets, (lo, hi)))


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


# ---------------------------------------------------------------- what a person sees: rest, hops, no hand



@dataclass(frozen=True)
class Stillness:
    """How much the arm's measured TCP moves while the reference rests (see :func:`stillness`).

    Attributes:
        rest_s: total time of the rest windows after their settling (s).
        windows: number of rest windows that contributed.
        path_mm_s: TCP path length over the windows divided by their total time (mm/s).
        p2p_mm: peak-to-peak per axis x, y, z (mm), the largest over the windows.
        std_mm: standard deviation per axis x, y, z (mm), pooled over the windows, each around its own mean.
    """

    rest_s: float
    windows: int
    path_mm_s: float
    p2p_mm: tuple[float, float, float]
    std_mm: tuple[float, float, float]

    @property
    def p2p_max_mm(self) -> float:
        """The largest peak-to-peak of the three axes (mm)."""
        return max(self.p2p_mm)

    @property
    def std_max_mm(self) -> float:
        """The largest standard deviation of the three axes (mm)."""
        return max(self.std_mm)

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"rest_s": self.rest_s, "windows": self.windows, "path_mm_s": self.path_mm_s,
                "p2p_mm": dict(zip(AXES, self.p2p_mm, strict=True)), "p2p_max_mm": self.p2p_max_mm,
                "std_mm": dict(zip(AXES, self.std_mm, strict=True)), "std_max_mm": self.std_max_mm}


@dataclass(frozen=True)
class TargetJumps:
    """Hops of the perceived target between consecutive frames (see :func:`target_jumps`).

    Attributes:
        count: triples whose second difference exceeds ``threshold_mm``.
        triples: triples of consecutive target messages with regular time gaps (the ones judged).
        threshold_mm: the second difference above which a triple is a jump (mm).
    """

    count: int
    triples: int
    threshold_mm: float

    @property
    def fraction(self) -> float | None:
        """``count / triples``; None without a triple."""
        return self.count / self.triples if self.triples else None

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"count": self.count, "triples": self.triples, "fraction": self.fraction,
                "threshold_mm": self.threshold_mm}


@dataclass(frozen=True)
class HandPresence:
    """Targets against the reference's "no hand in view" frames (see :func:`hand_presence`).

    Attributes:
        no_hand_frames: reference frames with no hand in view (rows of ``nan``).
        target_frames_without_hand: target messages whose nearest reference frame has no hand (a target on the
            body behind, or on furniture); None when the run logged no target stream.
        target_coverage: fraction of the reference frames with a hand (inside the run) for which the run logged a
            target within half a frame period; None without a target stream or without such a frame.
    """

    no_hand_frames: int
    target_frames_without_hand: int | None
    target_coverage: float | None

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"no_hand_frames": self.no_hand_frames, "target_frames_without_hand": self.target_frames_without_hand,
                "target_coverage": self.target_coverage}


def _frames(reference: Trajectory) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Every reference frame's time (s), increasing, and whether it has a hand."""
    t = np.concatenate((reference.t_s, reference.no_hand_t_s))
    hand = np.concatenate((np.ones(reference.t_s.size, bool), np.zeros(reference.no_hand_t_s.size, bool)))
    order = np.argsort(t, kind="stable")
    return t[order], hand[order]


def between_hand_frames(reference: Trajectory, t_s: FloatArray) -> NDArray[np.bool_]:
    """Whether each time ``t_s`` (s) lies on a reference frame with a hand or between two of them with no "no hand"
    frame in between, i.e. where interpolating the reference is honest. False outside the reference's frames."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    frames, hand = _frames(reference)
    if frames.size == 0:
        return np.zeros(t.shape, bool)
    right = np.searchsorted(frames, t, side="left")  # frames[right] >= t
    right_c = np.clip(right, 0, frames.size - 1)
    exact = (right < frames.size) & (frames[right_c] == t)
    left_c = np.clip(right - 1, 0, frames.size - 1)
    inside = (right > 0) & (right < frames.size)
    return np.where(exact, hand[right_c], inside & hand[left_c] & hand[right_c])


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) indices of each maximal run of True in ``flags``."""
    padded = np.concatenate(([False], flags, [False])).astype(np.int8)
    edges = np.diff(padded)
    return list(zip(np.flatnonzero(edges == 1).tolist(), (np.flatnonzero(edges == -1) - 1).tolist(), strict=True))


def rest_windows(reference: Trajectory, max_speed_m_s: float = REST_SPEED_M_S, settle_s: float = SETTLE_S,
                 gap_factor: float = JUMP_GAP_FACTOR) -> list[tuple[float, float]]:
    """The intervals (s) where the reference rests, each without its first ``settle_s`` (the arm settling).

    The reference's speed is the chord speed between consecutive frames with a hand (exact for a synthetic
    reference, whose still frames repeat the same position); an interval is at rest when that speed is below
    ``max_speed_m_s`` and it spans no "no hand" frame and no gap longer than ``gap_factor`` × the median frame
    period (a dropped frame says nothing of the motion in between). A window is a maximal chain of rest intervals;
    one that lasts no longer than ``settle_s`` contributes nothing.
    """
    t, p = reference.t_s, reference.p_m
    if t.size < 2:
        return []
    dt = np.diff(t)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    frames, _ = _frames(reference)
    next_frame = np.searchsorted(frames, t[:-1], side="right")  # the frame after each interval's start
    unbroken = frames[np.clip(next_frame, 0, frames.size - 1)] >= t[1:]  # no no-hand frame inside the interval
    regular = dt <= gap_factor * float(np.median(dt))
    windows = []
    for first, last in _runs((speed < max_speed_m_s) & unbroken & regular):
        start, end = float(t[first]) + settle_s, float(t[last + 1])
        if end > start:
            windows.append((start, end))
    return windows


def stillness(reference: Trajectory, robot: Trajectory, max_speed_m_s: float = REST_SPEED_M_S,
              settle_s: float = SETTLE_S) -> Stillness | None:
    """How much ``robot`` (the arm's measured TCP, metres) moves in the reference's :func:`rest_windows`.

    Each window (clipped to the robot's span) is the robot's piecewise-linear path from its position at the window's
    start, through its samples inside, to its position at the end. Path per second = Σ |Δp| over all windows /
    their total time (mm/s); peak-to-peak per axis = the largest max − min of any window (mm); std per axis =
    √(Σ (p − window mean)² / Σ n) over those points (mm). None when no rest window overlaps the robot.
    """
    if robot.t_s.size < 2:
        return None
    lo, hi = robot.span_s
    path_m, total_s, count = 0.0, 0.0, 0
    p2p_m = np.zeros(3)
    sq_m2, n_points = np.zeros(3), 0
    for start, end in rest_windows(reference, max_speed_m_s, settle_s):
        a, b = max(start, lo), min(end, hi)
        if b <= a:
            continue
        inner = (robot.t_s > a) & (robot.t_s < b)
        pts = np.concatenate((robot.at(np.array([a])), robot.p_m[inner], robot.at(np.array([b]))))
        path_m += float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        total_s += b - a
        count += 1
        p2p_m = np.maximum(p2p_m, np.ptp(pts, axis=0))
        sq_m2 += np.sum((pts - pts.mean(axis=0)) ** 2, axis=0)
        n_points += pts.shape[0]
    if count == 0:
        return None
    std_mm = np.sqrt(sq_m2 / n_points) * 1000.0
    p2p_mm = p2p_m * 1000.0
    return Stillness(total_s, count, path_m / total_s * 1000.0, (float(p2p_mm[0]), float(p2p_mm[1]), float(p2p_mm[2])),
                     (float(std_mm[0]), float(std_mm[1]), float(std_mm[2])))


def target_jumps(targets: Trajectory, threshold_m: float = JUMP_THRESHOLD_M,
                 gap_factor: float = JUMP_GAP_FACTOR) -> TargetJumps:
    """Count the hops of a target stream (metres, any frame): the triples of consecutive messages whose two time gaps
    are each at most ``gap_factor`` × the median gap, and, among them, those whose second difference
    ‖p[i+1] − 2 p[i] + p[i−1]‖ exceeds ``threshold_m``. Fast motion is not a hop: a hand's own acceleration changes
    the step between 30 Hz frames by ≲ 22 mm; a hop between fingertips changes it by the distance hopped, twice."""
    t, p = targets.t_s, targets.p_m
    if t.size < 3:
        return TargetJumps(0, 0, threshold_m * 1000.0)
    dt = np.diff(t)
    regular = dt <= gap_factor * float(np.median(dt))
    judged = regular[:-1] & regular[1:]
    second = np.linalg.norm(p[2:] - 2.0 * p[1:-1] + p[:-2], axis=1)
    return TargetJumps(int(np.count_nonzero(judged & (second > threshold_m))), int(np.count_nonzero(judged)),
                       threshold_m * 1000.0)


def hand_presence(reference: Trajectory, targets: Trajectory | None,
                  span_s: tuple[float, float] | None = None) -> HandPresence:
    """Targets against the reference's "no hand" frames. A target without a hand is one whose nearest reference
    frame (the earlier on a tie) is a "no hand" frame; coverage counts the reference frames with a hand inside
    ``span_s`` (s; default all) that have a target within half the median frame period."""
    no_hand = int(reference.no_hand_t_s.size)
    if targets is None:
        return HandPresence(no_hand, None, None)
    frames, hand = _frames(reference)
    tt = targets.t_s
    without = 0
    if frames.size and tt.size:
        right = np.clip(np.searchsorted(frames, tt), 0, frames.size - 1)
        left = np.clip(right - 1, 0, frames.size - 1)
        nearest = np.where(np.abs(frames[left] - tt) <= np.abs(frames[right] - tt), left, right)
        without = int(np.count_nonzero(~hand[nearest]))
    t_hand = reference.t_s
    if span_s is not None:
        t_hand = t_hand[(t_hand >= span_s[0]) & (t_hand <= span_s[1])]
    if t_hand.size == 0 or frames.size < 2:
        return HandPresence(no_hand, without, None)
    half_s = 0.5 * float(np.median(np.diff(frames)))
    if tt.size == 0:
        return HandPresence(no_hand, without, 0.0)
    right = np.clip(np.searchsorted(tt, t_hand), 0, tt.size - 1)
    left = np.clip(right - 1, 0, tt.size - 1)
    gap_s = np.minimum(np.abs(tt[left] - t_hand), np.abs(tt[right] - t_hand))
    return HandPresence(no_hand, without, float(np.count_nonzero(gap_s <= half_s)) / t_hand.size)
