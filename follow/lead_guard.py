"""How far a joint command may lead the arm's measured state: the envelope's bound on the arm's own motion.

The envelope's command stream respects the TCP speed cap, but a real arm lags it (a transport delay, then
servoJ's lookahead/gain law, :mod:`follow.servoj`) and then catches up — faster than the cap when the command has
run ahead. Under that law a joint's speed peaks where its acceleration is zero, i.e. where
``q_target − q = lookahead · q̇``; for the TCP, at any peak of ``|J q̇|`` (J fixed over the short motion),
``q̇ᵀJᵀJ (q_target − q − lookahead·q̇) = 0`` and Cauchy–Schwarz give ``|J q̇| ≤ |J (q_target − q)| / lookahead``.
So the arm can never outrun the cap while every target, when it reaches the law and for the period it holds there,
is within ``lookahead · cap`` (TCP) and ``lookahead · v_max`` (each joint) of where the arm is: the bound checked
on arrival is ``(lookahead · (1 − margin) − period) · cap``, the arm moving at most ``cap · period`` during that period.

:class:`LeadGuard` keeps that true for the command it is given: it predicts where the arm will be when this
command reaches the law — the measured joints and speeds carried through the commands still in transit, with the
same law (the transport delay from the identified command → motion delay minus the lookahead). Two stages:

* :meth:`LeadGuard.speed_scale`: once the current command's lead passes ``SOFT_FROM`` of the bound, the
  envelope's speed caps are scaled down linearly to 0 at the bound, so the command stream slows smoothly (within
  its acceleration limit) and the arm catches up;
* :meth:`LeadGuard.limit`: the last resort — a command whose lead is still beyond the bound is pulled toward the
  prediction until it is inside.

When the measured TCP speed itself comes within 2 % of the cap (the law of a real controller is not exactly this
one) the bound shrinks in proportion. Pure: numpy, numba and the kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from follow.frames import FloatArray
from follow.kinematics import URModel, _jacobian_kernel
from follow.profile import RobotConfig, SafetyConfig
from follow.servoj import DEFAULT_TRANSPORT_DELAY_S, servoj_advance, servoj_params, warm_up

LEAD_MARGIN = 0.03  # the lead is kept within 97 % of the bound (less a period's motion): the prediction's error
SOFT_FROM = 0.85  # lead, as a fraction of the bound, from which the command's speed caps scale down
GOVERN_FROM = 0.98  # measured TCP speed, as a fraction of the cap, from which the bound shrinks
MAX_TRANSPORT_S = 0.5  # longest transport delay the history covers, s


@dataclass
class LeadDecision:
    """What the guard did this cycle.

    Attributes:
        q_command_rad: the command to send (6,), rad.
        limited: the command was pulled toward the predicted arm.
        governed: the measured TCP speed was near the cap and the bound shrank.
        measured_tcp_speed_m_s: the arm's measured TCP speed (m/s).
        lead_m: the TCP lead of the (limited) command over the predicted arm (m).
    """

    q_command_rad: FloatArray
    limited: bool
    governed: bool
    measured_tcp_speed_m_s: float
    lead_m: float


@numba.njit(cache=True)
def _predict(q_m: FloatArray, qd_m: FloatArray, history: FloatArray, head: int, n_transit: int, gain: float,
             lookahead_s: float, h_s: float, n_sub: int, vmax: float, amax: float) -> FloatArray:  # pragma: no cover
    """The joints (6,) when the next command reaches the law: from (q_m, qd_m), ``n_transit`` periods under the
    commands still in transit — the last ``n_transit`` rows of the ring ``history`` before ``head``, oldest first."""
    q = q_m.copy()
    qd = qd_m.copy()
    size = history.shape[0]
    for i in range(n_transit):
        target = history[(head - n_transit + i) % size]
        servoj_advance(q, qd, target, gain, lookahead_s, h_s, n_sub, vmax, amax)
    return q


@numba.njit(cache=True)
def _linear_speed(J: FloatArray, v: FloatArray) -> float:  # pragma: no cover
    """|J[:3] · v| (m/s for joint speeds v, m for joint offsets)."""
    total = 0.0
    for i in range(3):
        acc = 0.0
        for k in range(v.shape[0]):
            acc += J[i, k] * v[k]
        total += acc * acc
    return math.sqrt(total)


@numba.njit(cache=True)
def _ratio(q_c: FloatArray, q_p: FloatArray, J_p: FloatArray, bound_tcp: float,
           bound_joint: FloatArray) -> tuple[float, float]:  # pragma: no cover
    """(worst of lead / bound over the TCP and the joints, the TCP lead m) of command ``q_c`` over ``q_p``."""
    e = q_c - q_p
    lead = _linear_speed(J_p, e)
    worst = lead / bound_tcp
    for k in range(e.shape[0]):
        worst = max(worst, abs(e[k]) / bound_joint[k])
    return worst, lead


@numba.njit(cache=True)
def _assess(q_c: FloatArray, q_m: FloatArray, qd_m: FloatArray, history: FloatArray, dh: FloatArray,
            v_max: FloatArray, p: FloatArray) -> tuple[float, FloatArray, FloatArray, float, float, bool]:  # pragma: no cover
    """One cycle of :meth:`LeadGuard.speed_scale` in compiled code: (speed scale, predicted arm q_p, Jacobian at
    q_p, measured TCP speed m/s, TCP lead bound m, governed). ``dh`` rows d, a, alpha; ``p`` packs (gain, lookahead
    s, substep s, substeps, speed limit, accel limit, horizon s, cap m/s, govern-from, soft-from, ring head, commands
    in transit) — few arguments, because each one costs the call ≈ 1 µs of type dispatch."""
    gain, lookahead_s, h_s, n_sub, vmax, amax = p[0], p[1], p[2], int(p[3]), p[4], p[5]
    horizon_s, cap, govern_from, soft_from, head, n_transit = p[6], p[7], p[8], p[9], int(p[10]), int(p[11])
    v_meas = _linear_speed(_jacobian_kernel(dh[0], dh[1], dh[2], q_m), qd_m)
    bound_tcp = horizon_s * cap
    governed = v_meas > govern_from * cap
    if governed:
        bound_tcp *= govern_from * cap / v_meas
    q_p = _predict(q_m, qd_m, history, head, n_transit, gain, lookahead_s, h_s, n_sub, vmax, amax)
    J_p = _jacobian_kernel(dh[0], dh[1], dh[2], q_p)
    ratio, _ = _ratio(q_c, q_p, J_p, bound_tcp, horizon_s * v_max)
    scale = 1.0 if ratio <= soft_from else max(0.0, (1.0 - ratio) / (1.0 - soft_from))
    return scale, q_p, J_p, v_meas, bound_tcp, governed


@dataclass
class LeadAssessment:
    """The guard's view of the current command (see :meth:`LeadGuard.speed_scale`).

    Attributes:
        scale: factor in [0, 1] for the envelope's speed caps.
        q_predicted_rad: where the arm will be when the next command reaches the law (6,), rad.
        measured_tcp_speed_m_s: the arm's measured TCP speed, m/s.
        bound_tcp_m: the TCP lead bound this cycle, m.
        governed: the bound was lowered because the measured speed is near the cap.
    """

    scale: float
    q_predicted_rad: FloatArray
    jacobian_predicted: FloatArray
    measured_tcp_speed_m_s: float
    bound_tcp_m: float
    governed: bool


class LeadGuard:
    """Bounds the command's lead over the arm (see the module docstring).

    Args:
        robot: the robot section (period, servoJ lookahead and gain, joint limits).
        safety: the safety section (the TCP speed cap).
        model: the arm's kinematics.
        v_max_rad_s: the envelope's joint speed limits (6,), rad/s.
    """

    def __init__(self, robot: RobotConfig, safety: SafetyConfig, model: URModel, v_max_rad_s: FloatArray) -> None:
        warm_up()
        self.model = model
        self.params = servoj_params(robot, DEFAULT_TRANSPORT_DELAY_S)
        self.dt_s = float(robot.control_period_s)
        self.cap_m_s = float(safety.max_tcp_speed_m_s)
        self.v_max_rad_s = np.asarray(v_max_rad_s, dtype=np.float64)
        self.n_sub, self.h_s = self.params.substeps
        size = max(2, math.ceil(MAX_TRANSPORT_S / self.dt_s) + 1)
        self._history = np.zeros((size, 6))
        self._head = 0
        self.transport_s = DEFAULT_TRANSPORT_DELAY_S
        p = self.params
        self._dh = model.dh_table
        self._packed = np.array([p.gain, p.lookahead_s, self.h_s, self.n_sub, p.max_speed_rad_s, p.max_accel_rad_s2,
                                 self.horizon_s, self.cap_m_s, GOVERN_FROM, SOFT_FROM, 0.0, 0.0])
        self._joint_bound = self.horizon_s * self.v_max_rad_s
        # compile the kernels now (or load them from numba's cache), not in a control cycle
        self.limit(np.zeros(6), self.speed_scale(np.zeros(6), np.zeros(6), np.zeros(6)))

    def reset(self, q_rad: FloatArray) -> None:
        """Forget the commands in transit; the arm at rest at ``q_rad`` (6,), rad."""
        self._history[:] = np.asarray(q_rad, dtype=np.float64)
        self._head = 0

    def set_command_to_motion_s(self, delay_s: float) -> None:
        """The arm's command → motion delay (s), identified or fixed: the transport is that minus the lookahead."""
        self.transport_s = min(MAX_TRANSPORT_S, max(0.0, float(delay_s) - self.params.lookahead_s))

    @property
    def transit_cycles(self) -> int:
        """Commands in transit when one is sent (the transport delay in whole periods)."""
        return min(self._history.shape[0] - 1, max(0, math.floor(self.transport_s / self.dt_s + 0.5)))

    def predicted_arm_rad(self, q_measured_rad: FloatArray, qd_measured_rad_s: FloatArray) -> FloatArray:
        """Where the arm will be (6,), rad, when the next command reaches the law."""
        p = self.params
        return _predict(np.asarray(q_measured_rad, dtype=np.float64), np.asarray(qd_measured_rad_s, dtype=np.float64),
                        self._history, self._head, self.transit_cycles, p.gain, p.lookahead_s, self.h_s, self.n_sub,
                        p.max_speed_rad_s, p.max_accel_rad_s2)

    @property
    def horizon_s(self) -> float:
        """The lead bound as time at the cap, s: the lookahead less the margin and one period (the lead is checked
        when a command reaches the law; over the period it then holds, the arm moves up to cap × period further)."""
        return max((1.0 - LEAD_MARGIN) * self.params.lookahead_s - self.dt_s, 0.1 * self.params.lookahead_s)

    @property
    def history(self) -> FloatArray:
        """The ring of commands sent (rows, 6), rad, for :func:`_assess` (oldest overwritten first)."""
        return self._history

    @property
    def joint_bound(self) -> FloatArray:
        """The per-joint lead bound (6,), rad: the horizon times the joint speed limits."""
        return self._joint_bound

    def kernel_params(self) -> FloatArray:
        """The packed parameters of :func:`_assess` for this cycle (the ring's head and the commands in transit
        filled in); the envelope's compiled cycle calls the guard's kernels with them."""
        packed = self._packed
        packed[10], packed[11] = self._head, self.transit_cycles
        return packed

    def speed_scale(self, q_command_rad: FloatArray, q_measured_rad: FloatArray,
                    qd_measured_rad_s: FloatArray) -> LeadAssessment:
        """The current command against the arm predicted from its measured joints (6,) rad and speeds (6,) rad/s."""
        scale, q_p, J_p, v_meas, bound, governed = _assess(
            np.asarray(q_command_rad, dtype=np.float64), np.asarray(q_measured_rad, dtype=np.float64),
            np.asarray(qd_measured_rad_s, dtype=np.float64), self._history, self._dh, self.v_max_rad_s,
            self.kernel_params())
        return LeadAssessment(float(scale), q_p, J_p, float(v_meas), float(bound), bool(governed))

    def limit(self, q_command_rad: FloatArray, view: LeadAssessment) -> LeadDecision:
        """The command, pulled toward the predicted arm of ``view`` (from :meth:`speed_scale` this cycle) when its
        lead is beyond the bound (call :meth:`remember` with what is finally sent)."""
        q_c = np.asarray(q_command_rad, dtype=np.float64)
        q_p = view.q_predicted_rad
        ratio, lead = _ratio(q_c, q_p, view.jacobian_predicted, view.bound_tcp_m, self._joint_bound)
        if ratio <= 1.0:
            return LeadDecision(q_c, False, view.governed, view.measured_tcp_speed_m_s, lead)
        q_out = q_p + (q_c - q_p) / ratio
        return LeadDecision(q_out, True, view.governed, view.measured_tcp_speed_m_s, lead / ratio)

    def remember(self, q_sent_rad: FloatArray) -> None:
        """Note a command as sent (it is in transit from now on)."""
        self._history[self._head % self._history.shape[0]] = q_sent_rad
        self._head = (self._head + 1) % self._history.shape[0]
