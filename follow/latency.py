"""Online identification of a robot arm's command → motion delay from its own joint feedback.

A UR arm driven by servoJ moves some 35 ms after each joint command: a pure transport delay of a few milliseconds plus
the lag of the controller's servo filter. :class:`DelayEstimator` identifies that delay while the arm works, so that
a predictor can compensate it.

Method. Every control cycle ``t`` the estimator forms the joint *velocity* signals (per-cycle differences, rad per
cycle) of the command, ``u_t = c_t − c_{t−1}``, and of the measured joints, ``y_t = m_t − m_{t−1}``, and keeps, for
every lag ``k`` from −2 to ``K = ⌊max_delay_s / period_s⌋`` cycles, the exponentially forgotten cross-correlation
summed over the joints and the two energies paired with it:

    R_k ← λ·R_k + u_{t−k} · y_t        E^u_k ← λ·E^u_k + |u_{t−k}|²        E^y_k ← λ·E^y_k + |y_t|²

with ``λ = exp(−period_s / window_s)`` (a forgetting time constant of ``window_s``). The normalised correlation
``ρ_k = R_k / √(E^u_k · E^y_k)`` lies in [−1, 1]; the lag of its peak, refined below one cycle by a parabola through the
peak and its two neighbours, is the delay. Velocities rather than positions are correlated because positions are
dominated by their offset and slow drift (every lag correlates almost perfectly), while velocities carry the motion.
For motion that is slow against the servo's bandwidth (a hand being followed), the peak of the velocity
cross-correlation sits at the mean of the arm's impulse response, its low-frequency group delay: for servoJ's
"acceleration = gain·(target(t − d) − q − L·q̇)" that is ``d + L``, exactly the lag of a ramp.

Why it is cheap. An update costs ``O((K + 3) · n_joints)`` multiply-adds — a ring buffer of the last ``K + 1`` command
velocities, each correlated once with the newest measured velocity — and never a recompute over the window: the
forgetting makes every sum a one-line recursion. That is about 1.5k multiply-adds at 500 Hz with a 0.5 s search, done
in one numba kernel: ≈ 3 µs per :meth:`DelayEstimator.update` call (timeit, hot loop, 253 lags; ≈ 2 µs at 125 Hz),
where the same update written with numpy array operations costs ≈ 22 µs, almost all of it call overhead. The peak
search is ``O(K)``, in a second kernel (≈ 2 µs), and only runs when a property is read after new data.

When it answers ``None`` (see :attr:`DelayEstimator.status`):

- ``"too few samples"``: fewer than ``K + 3`` velocity samples plus half a window since the last :meth:`reset`;
- ``"not excited"``: the forgotten RMS joint speed of the command is below ``min_speed_rad_s`` (an arm at rest, or
  one that stood still long enough for the old motion to be forgotten: the RMS speed decays as
  ``exp(−t / (2·window_s))`` at rest, from 0.08 rad/s below 0.02 rad/s in under 3 windows);
- ``"weak peak"``: the peak correlation is below ``min_correlation`` (default :data:`MIN_CORRELATION` = 0.5: the
  delayed command explains only ρ² = a quarter of the measured velocity's energy, i.e. the measured motion is not the
  command's, or white noise on it carries three times the motion's energy);
- ``"ambiguous"``: another lobe, separated from the peak by a valley below half its height, reaches 0.9 of it
  (periodic motion whose period fits in the search range), or the correlation never falls more than
  :data:`MIN_PEAK_DROP` below its peak over the searched lags (constant-velocity motion: every lag fits);
- ``"boundary"``: the peak is at the last lag (≥ ``max_delay_s``: the true delay is longer than the search, or there is
  none), at the first one (the measurement leads the command), or interpolates to more than one cycle before lag 0.

A peak that interpolates to between −1 and 0 cycles is read as no delay (0 s). Non-finite inputs are skipped as if
that cycle had not happened.

Pure: numpy and numba only, no files, clocks or threads.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from follow.frames import FloatArray

MIN_CORRELATION = 0.5
"""Default lowest normalised peak correlation at which a delay is reported (dimensionless)."""

MIN_PEAK_DROP = 0.02
"""The normalised correlation must fall at least this far below its peak somewhere in the searched lags."""

AMBIGUITY_RATIO = 0.9
"""A second lobe reaching this fraction of the peak makes the peak ambiguous…"""

AMBIGUITY_VALLEY = 0.5
"""…when the correlation between them dips below this fraction of the peak (so that they are distinct lobes)."""

NEGATIVE_LAGS = 2
"""Lags before 0 that are correlated too, so that a delay of 0 cycles has a peak with two neighbours."""

_TINY = 1e-280  # forgotten sums below this are flushed to zero (denormals would slow the kernels after long rests)

_STATUS = ("identified", "too few samples", "not excited", "weak peak", "ambiguous", "boundary")
_IDENTIFIED, _FEW, _NOT_EXCITED, _WEAK, _AMBIGUOUS, _BOUNDARY = range(6)

# integer state: has a previous sample, newest u slot, velocity samples seen, newest y slot
_HAS_PREV, _U_POS, _N_VEL, _Y_POS = range(4)


@numba.njit(cache=True)
def _update(q_cmd: FloatArray, q_meas: FloatArray, lam: float, prev: FloatArray, state: NDArray[np.int64],
            weight: FloatArray, u_hist: FloatArray, y_hist: FloatArray, r: FloatArray, euu: FloatArray,
            eyy: FloatArray) -> None:  # pragma: no cover
    """One control cycle of :meth:`DelayEstimator.update`, in place. ``u_hist`` (K + 1, n + 1) and ``y_hist``
    (negative lags + 1, n + 1) are rings of velocities (rad per cycle) whose last column holds each row's energy;
    ``r``, ``euu``, ``eyy`` are indexed by lag + negative lags."""
    n = q_cmd.shape[0]
    for j in range(n):
        if not (math.isfinite(q_cmd[j]) and math.isfinite(q_meas[j])):
            return
    if state[_HAS_PREV] == 0:
        for j in range(n):
            prev[0, j] = q_cmd[j]
            prev[1, j] = q_meas[j]
        state[_HAS_PREV] = 1
        return
    m = u_hist.shape[0]
    n_neg = y_hist.shape[0] - 1
    pos = state[_U_POS] + 1
    if pos >= m:
        pos = 0
    ypos = state[_Y_POS] + 1
    if ypos > n_neg:
        ypos = 0
    uu = 0.0
    yy = 0.0
    for j in range(n):
        u = q_cmd[j] - prev[0, j]
        y = q_meas[j] - prev[1, j]
        prev[0, j] = q_cmd[j]
        prev[1, j] = q_meas[j]
        u_hist[pos, j] = u
        y_hist[ypos, j] = y
        uu += u * u
        yy += y * y
    u_hist[pos, n] = uu
    y_hist[ypos, n] = yy
    n_vel = state[_N_VEL] + 1
    state[_N_VEL] = n_vel
    state[_U_POS] = pos
    state[_Y_POS] = ypos
    peak_energy = 0.0
    # lags k ≥ 0: the command k cycles ago against the newest measurement
    for k in range(m):
        i = n_neg + k
        rk = lam * r[i]
        ek = lam * euu[i]
        fk = lam * eyy[i]
        if k < n_vel:
            slot = pos - k
            if slot < 0:
                slot += m
            acc = 0.0
            for j in range(n):
                acc += u_hist[slot, j] * y_hist[ypos, j]
            rk += acc
            ek += u_hist[slot, n]
            fk += yy
        r[i] = rk
        euu[i] = ek
        eyy[i] = fk
        peak_energy = max(peak_energy, ek, fk)
    # lags −g < 0: the newest command against the measurement g cycles ago
    for g in range(1, n_neg + 1):
        i = n_neg - g
        rk = lam * r[i]
        ek = lam * euu[i]
        fk = lam * eyy[i]
        if g < n_vel:
            slot = ypos - g
            if slot < 0:
                slot += n_neg + 1
            acc = 0.0
            for j in range(n):
                acc += u_hist[pos, j] * y_hist[slot, j]
            rk += acc
            ek += uu
            fk += y_hist[slot, n]
        r[i] = rk
        euu[i] = ek
        eyy[i] = fk
    weight[0] = lam * weight[0] + 1.0
    weight[1] = lam * weight[1] + uu
    if peak_energy < _TINY:
        r[:] = 0.0
        euu[:] = 0.0
        eyy[:] = 0.0
        weight[1] = 0.0


@numba.njit(cache=True)
def _analyse(r: FloatArray, euu: FloatArray, eyy: FloatArray, n_neg: int, min_corr: float, min_drop: float,
             ratio: float, valley: float) -> tuple[int, float, float]:  # pragma: no cover
    """The peak of the normalised cross-correlation: (status code, interpolated lag in cycles or NaN, peak
    correlation in [−1, 1])."""
    nl = r.shape[0]
    rho = np.zeros(nl)
    best = 0
    for i in range(nl):
        den = euu[i] * eyy[i]
        if den > 0.0:
            rho[i] = min(1.0, max(-1.0, r[i] / math.sqrt(den)))
        if rho[i] > rho[best]:
            best = i
    peak = rho[best]
    if peak < min_corr:
        return _WEAK, math.nan, peak
    if best == 0 or best == nl - 1:
        return _BOUNDARY, math.nan, peak
    lowest = peak
    for i in range(nl):
        lowest = min(lowest, rho[i])
    if peak - lowest < min_drop:
        return _AMBIGUOUS, math.nan, peak
    # a second lobe: a lag as high as ratio·peak beyond a valley below valley·peak
    for step in (-1, 1):
        dip = peak
        i = best + step
        while 0 <= i < nl:
            dip = min(dip, rho[i])
            if dip < valley * peak and rho[i] >= ratio * peak:
                return _AMBIGUOUS, math.nan, peak
            i += step
    a = rho[best - 1]
    b = rho[best]
    c = rho[best + 1]
    curv = a - 2.0 * b + c
    offset = 0.5 * (a - c) / curv if curv < 0.0 else 0.0
    lag = best - n_neg + offset
    if lag < -1.0:
        return _BOUNDARY, math.nan, peak
    return _IDENTIFIED, max(lag, 0.0), peak


class DelayEstimator:
    """Identifies, online, the delay (s) between the joint commands sent to an arm and its measured motion.

    Feed :meth:`update` once per control cycle; read :attr:`delay_s` (``None`` until identified) and
    :attr:`correlation` (confidence). See the module docstring for the method and for when it answers ``None``.
    """

    def __init__(self, period_s: float, max_delay_s: float = 0.5, window_s: float = 2.0,
                 min_speed_rad_s: float = 0.02, *, min_correlation: float = MIN_CORRELATION,
                 n_joints: int = 6) -> None:
        """``period_s``: the fixed control period of the samples (s; 0.002 at 500 Hz, 0.008 at 125 Hz).
        ``max_delay_s``: the longest delay searched (s; lags 0 … max_delay_s, a peak at the last lag is rejected).
        ``window_s``: the time constant of the exponential forgetting (s). ``min_speed_rad_s``: the forgotten RMS
        joint speed of the command (rad/s, per joint) below which the signal is not excited enough to identify a
        delay. ``min_correlation``: the lowest normalised peak correlation accepted (dimensionless, in (−1, 1]).
        ``n_joints``: the length of each joint vector."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be a positive number of seconds, got {period_s}")
        if not (math.isfinite(max_delay_s) and max_delay_s >= 2.0 * period_s):
            raise ValueError(f"max_delay_s must be at least two periods ({2.0 * period_s} s), got {max_delay_s}")
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s must be a positive number of seconds, got {window_s}")
        if not (math.isfinite(min_speed_rad_s) and min_speed_rad_s >= 0.0):
            raise ValueError(f"min_speed_rad_s must be ≥ 0 rad/s, got {min_speed_rad_s}")
        if not (-1.0 < min_correlation <= 1.0):
            raise ValueError(f"min_correlation must lie in (−1, 1], got {min_correlation}")
        if n_joints < 1:
            raise ValueError(f"n_joints must be ≥ 1, got {n_joints}")
        self.period_s = float(period_s)
        self.max_delay_s = float(max_delay_s)
        self.window_s = float(window_s)
        self.min_speed_rad_s = float(min_speed_rad_s)
        self.min_correlation = float(min_correlation)
        self.n_joints = int(n_joints)
        self.max_lag_cycles = math.floor(max_delay_s / period_s + 1e-9)
        """The last lag searched (cycles); a peak there is a boundary."""
        self.min_samples = self.max_lag_cycles + 1 + NEGATIVE_LAGS + math.ceil(0.5 * window_s / period_s)
        """Velocity samples needed since :meth:`reset` before a delay is reported."""
        self._lam = math.exp(-period_s / window_s)
        self._shape = (self.n_joints,)
        n_lags = self.max_lag_cycles + 1 + NEGATIVE_LAGS
        self._prev = np.zeros((2, self.n_joints))
        self._state = np.zeros(4, dtype=np.int64)
        self._weight = np.zeros(2)  # forgotten sample count, forgotten Σ|u|²
        self._u_hist = np.zeros((self.max_lag_cycles + 1, self.n_joints + 1))
        self._y_hist = np.zeros((NEGATIVE_LAGS + 1, self.n_joints + 1))
        self._r = np.zeros(n_lags)
        self._euu = np.zeros(n_lags)
        self._eyy = np.zeros(n_lags)
        self._seen = -1
        self._status = _FEW
        self._delay: float | None = None
        self._peak = 0.0
        self.reset()
        warm_up()

    def reset(self) -> None:
        """Forget every sample: the next :meth:`update` starts from scratch."""
        for a in (self._prev, self._weight, self._u_hist, self._y_hist, self._r, self._euu, self._eyy):
            a[...] = 0.0
        self._state[:] = 0
        self._seen = -1

    def update(self, q_command_rad: FloatArray, q_measured_rad: FloatArray) -> None:
        """Add one control cycle: the joint command sent this cycle and the joints measured this cycle, both
        (n_joints,) rad. A cycle with any non-finite value is skipped (as if it had not happened)."""
        q_c = np.asarray(q_command_rad, dtype=np.float64)
        q_m = np.asarray(q_measured_rad, dtype=np.float64)
        if q_c.shape != self._shape or q_m.shape != self._shape:
            raise ValueError(f"expected joint vectors of shape {self._shape}, got {q_c.shape} and {q_m.shape}")
        _update(q_c, q_m, self._lam, self._prev, self._state, self._weight, self._u_hist, self._y_hist, self._r,
                self._euu, self._eyy)

    def _refresh(self) -> None:
        seen = int(self._state[_N_VEL])
        if seen == self._seen:
            return
        self._seen = seen
        self._delay = None
        if seen == 0:
            self._status, self._peak = _FEW, 0.0
            return
        code, lag, peak = _analyse(self._r, self._euu, self._eyy, NEGATIVE_LAGS, self.min_correlation, MIN_PEAK_DROP,
                                   AMBIGUITY_RATIO, AMBIGUITY_VALLEY)
        self._peak = float(peak)
        if seen < self.min_samples:
            code = _FEW
        elif self.command_speed_rad_s < self.min_speed_rad_s:
            code = _NOT_EXCITED
        self._status = int(code)
        if code == _IDENTIFIED:
            self._delay = float(lag) * self.period_s

    @property
    def delay_s(self) -> float | None:
        """The identified command → motion delay (s, ≥ 0, below ``max_delay_s``), or ``None`` when not identified
        (:attr:`status` says why)."""
        self._refresh()
        return self._delay

    @property
    def correlation(self) -> float:
        """The normalised peak cross-correlation of command and measured joint velocities, in [−1, 1] (1: the
        measured motion is the command, delayed); 0 before any data. A confidence for logs."""
        self._refresh()
        return self._peak

    @property
    def status(self) -> str:
        """Why :attr:`delay_s` is what it is: ``"identified"``, ``"too few samples"``, ``"not excited"``,
        ``"weak peak"``, ``"ambiguous"`` or ``"boundary"``."""
        self._refresh()
        return _STATUS[self._status]

    @property
    def command_speed_rad_s(self) -> float:
        """The forgotten RMS joint speed of the command (rad/s, per joint; 0 before any data): the excitation."""
        count, energy = float(self._weight[0]), float(self._weight[1])
        if count <= 0.0:
            return 0.0
        return math.sqrt(energy / (count * self.n_joints)) / self.period_s


_compiled = [False]


def warm_up() -> None:
    """Compile (or load from numba's cache) the estimator's kernels now, so that no JIT time lands in a control
    cycle; every :class:`DelayEstimator` calls it when it is built."""
    if not _compiled[0]:
        z = np.zeros(6)
        lags = np.zeros(4 + NEGATIVE_LAGS)
        _update(z, z, 0.5, np.zeros((2, 6)), np.zeros(4, dtype=np.int64), np.zeros(2), np.zeros((4, 7)),
                np.zeros((NEGATIVE_LAGS + 1, 7)), lags, lags.copy(), lags.copy())
        _analyse(lags, lags, lags, NEGATIVE_LAGS, MIN_CORRELATION, MIN_PEAK_DROP, AMBIGUITY_RATIO, AMBIGUITY_VALLEY)
        _compiled[0] = True
