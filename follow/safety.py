"""The safety envelope every joint command passes, whatever the planner.

Each control cycle :meth:`SafetyEnvelope.filter` turns the planner's setpoint into the command actually sent:

1. a non-finite setpoint, or no fresh target for ``stale_target_s``, or a pose the workspace cannot reach: the arm
   decelerates to rest within the acceleration limit (never a jump, never a NaN);
2. the setpoint is clamped into the joint limits shrunk by ``joint_limit_margin_rad`` and its TCP into the workspace
   box shrunk by ``workspace_margin_m``;
3. the velocity toward it — the setpoint's own velocity fed forward, plus closing the remaining gap no faster
   than a braking curve allows (so that the arm can stop at the setpoint) — is scaled (direction kept) to the
   joint speed limits, the TCP speed cap and MoveIt Servo's singularity scaling (condition number of the
   Jacobian: full speed below ``singularity_slow_from``, linearly down to a halt at ``singularity_halt_at``, only
   when moving toward the singularity);
4. the change of joint velocity is limited to the acceleration limit, and no joint moves toward its hard limit faster
   than a stop at that limit allows (so a halt never runs into a joint limit);
5. the TCP brakes before the faces of the workspace box: the command is kept only when the whole stop that could
   follow it (a halt at the acceleration limit, every joint slowing in proportion) provably keeps the TCP inside the
   box — its path bounded through the Jacobian plus a curvature bound from the arm's levers
   (:func:`tcp_path_deviation_bound_m`); otherwise it is blended toward braking, at most all the way to the stop
   already certified the cycle before ("workspace_brake");
6. last, a command whose TCP would leave the workspace box itself is refused: the arm brakes at the acceleration
   limit instead, or, when even that would leave the box, the previous command is held (step 5 leaves this to the
   rare cases a hard joint limit bends the stop).

Events are reported on their rising edge (the first cycle a kind becomes active), and counted per kind in
:attr:`SafetyEnvelope.counts`; an event's detail text is only built on that rising edge, and the forward kinematics,
Jacobian and condition number of an unchanged configuration are reused (an arm at rest costs little per cycle).
Pure: numpy and the kinematics only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from follow.errors import SafetyError
from follow.frames import FloatArray
from follow.kinematics import URModel, manipulability_condition
from follow.latency import DelayEstimator
from follow.lead_guard import LeadAssessment, LeadGuard
from follow.profile import RobotConfig, SafetyConfig

EVENT_KINDS = (
    "nan_setpoint",
    "stale_target_halt",
    "joint_position_clamped",
    "workspace",
    "workspace_unreachable",
    "workspace_hold",
    "workspace_brake",
    "joint_velocity_clamped",
    "joint_accel_clamped",
    "tcp_speed_clamped",
    "singularity_slow",
    "singularity_halt",
    "arm_lead_limited",
    "measured_speed_governed",
)


Detail = Callable[[], str]
"""Builds an event's detail text; called only on the event's rising edge."""

_CACHE_SIZE = 4  # configurations whose FK / Jacobian are kept (setpoint, command, probe)
_BOX_SLACK_M = 1e-12  # what the box-braking bound keeps in hand for floating point, m
_BLEND_STEPS = 16  # bisection steps of the braking blend (resolution 2⁻¹⁶ of the velocity change)
_DELAY_REFRESH_CYCLES = 25  # how often the lead bound takes the newest identified delay (50 ms at 500 Hz)


@dataclass
class SafetyEvent:
    """Something the envelope clamped or refused. ``kind`` is one of :data:`EVENT_KINDS`."""

    kind: str
    detail: str
    t_s: float = 0.0


@dataclass
class SafetyDecision:
    """What the envelope lets through this cycle.

    Attributes:
        q_command_rad: the joint command to send (6,), rad — always finite and inside the envelope.
        events: kinds that became active this cycle.
        active: every kind active this cycle (rising edges and continuing ones).
        halted: the arm is being brought to (or held at) rest: stale target, NaN setpoint, singularity halt.
        speed_scale: the singularity speed scale in [0, 1] (0 when halted).
    """

    q_command_rad: FloatArray
    events: list[SafetyEvent] = field(default_factory=list)
    active: frozenset[str] = frozenset()
    halted: bool = False
    speed_scale: float = 1.0


@numba.njit(cache=True)
def _velocity_toward(target: FloatArray, q_set_prev: FloatArray, has_prev: bool, q: FloatArray,
                     v_max: FloatArray, a: float, dt: float) -> tuple[FloatArray, float]:  # pragma: no cover
    """The closing velocity of :meth:`SafetyEnvelope._desired_velocity` (rad/s) and the joint speed scale it needs
    (≥ 1: within the limits; inf: at rest), element by element in the same operation order as numpy would."""
    n = target.shape[0]
    v_set = np.zeros(n)
    if has_prev:
        plausible = True
        for i in range(n):
            v_set[i] = (target[i] - q_set_prev[i]) / dt
            if not abs(v_set[i]) <= v_max[i]:
                plausible = False
        if not plausible:
            v_set[:] = 0.0
    v_des = np.empty(n)
    scale = math.inf
    for i in range(n):
        gap = target[i] - q[i] - v_set[i] * dt
        sign = 1.0 if gap > 0.0 else (-1.0 if gap < 0.0 else 0.0)
        # braking curve: the closing speed from which a discrete stop at `a` ends exactly on the setpoint
        v_gap = sign * a * (math.sqrt(0.25 * dt * dt + 2.0 * abs(gap) / a) - 0.5 * dt)
        v_des[i] = v_set[i] + (v_gap if abs(v_gap) * dt < abs(gap) else gap / dt)
        mag = abs(v_des[i])
        if mag > 0.0:
            scale = min(scale, v_max[i] / mag)
    return v_des, scale


@numba.njit(cache=True)
def _brake_before(v: FloatArray, q: FloatArray, lo: FloatArray, hi: FloatArray, a: float,
                  dt: float) -> tuple[FloatArray, bool]:  # pragma: no cover
    """``v`` (rad/s) capped, joint by joint, at the braking speed toward the hard limits ``lo`` / ``hi`` (rad)."""
    # a stop from a speed between two multiples of a·dt runs up to a·dt²/8 further than the curve says
    slack = 0.125 * a * dt * dt
    out = v.copy()
    capped = False
    for i in range(v.shape[0]):
        room_hi = max(hi[i] - q[i] - slack, 0.0)
        room_lo = max(q[i] - lo[i] - slack, 0.0)
        cap_hi = a * (math.sqrt(0.25 * dt * dt + 2.0 * room_hi / a) - 0.5 * dt)
        cap_lo = a * (math.sqrt(0.25 * dt * dt + 2.0 * room_lo / a) - 0.5 * dt)
        if out[i] > cap_hi:
            out[i] = cap_hi
            capped = True
        elif out[i] < -cap_lo:
            out[i] = -cap_lo
            capped = True
    return out, capped


@numba.njit(cache=True)
def _path_bound(dq: FloatArray, lever: FloatArray) -> float:  # pragma: no cover
    """``M`` of :func:`tcp_path_deviation_bound_m`: Σ_j Σ_k |Δq_j| |Δq_k| R_max(j,k), m."""
    total = 0.0
    before = 0.0
    for k in range(dq.shape[0]):
        d = abs(dq[k])
        total += lever[k] * d * (d + 2.0 * before)
        before += d
    return total


@numba.njit(cache=True)
def _levers_along(J: FloatArray, lever: FloatArray, dq: FloatArray) -> FloatArray:  # pragma: no cover
    """Bounds (m) on each axis's distance to the flange along ``q + s·dq``, s ∈ [0, 1], from the Jacobian at ``q``:
    ``|J_lin[:, k]|`` is that distance at ``q``, and only the later joints change it, by at most their lever times
    their travel; never above the configuration-free ``lever``."""
    n = dq.shape[0]
    out = np.empty(n)
    after = 0.0
    for k in range(n - 1, -1, -1):
        rho = math.sqrt(J[0, k] * J[0, k] + J[1, k] * J[1, k] + J[2, k] * J[2, k])
        out[k] = min(lever[k], rho + after)
        after += lever[k] * abs(dq[k])
    return out


@numba.njit(cache=True)
def _stop_fits_box(v: FloatArray, p0: FloatArray, J: FloatArray, lo: FloatArray, hi: FloatArray, lever: FloatArray,
                   a: float, dt: float) -> bool:  # pragma: no cover
    """Whether commanding ``v`` (rad/s) for one cycle from a configuration with TCP ``p0`` (m) and Jacobian ``J``,
    then stopping at the acceleration limit ``a`` with every joint slowing in proportion, provably keeps the TCP in
    the box ``lo`` … ``hi`` (m).

    That motion stays on the joint-space segment ``q + s·Δ``, s ∈ [0, 1], ``Δ = v·(dt + max|v| / (2a))`` (a discrete
    proportional stop runs at most ``max|v|/(2a)`` times its first velocity); along it the TCP is at most
    ``s·(J Δ) + ½ s² M`` from ``p0`` along any axis, so the end (s = 1) bounds the whole path.
    """
    peak = 0.0
    for k in range(v.shape[0]):
        peak = max(peak, abs(v[k]))
    if peak == 0.0:
        return True
    c = dt + 0.5 * peak / a
    dq = v * c
    bend = 0.5 * _path_bound(dq, _levers_along(J, lever, dq)) + _BOX_SLACK_M
    for i in range(3):
        lin = 0.0
        for k in range(v.shape[0]):
            lin += J[i, k] * dq[k]
        if lin + bend > hi[i] - p0[i] or bend - lin > p0[i] - lo[i]:
            return False
    return True


@numba.njit(cache=True)
def _brake_before_box(v: FloatArray, v_prev: FloatArray, q: FloatArray, p0: FloatArray, J: FloatArray,
                      lo: FloatArray, hi: FloatArray, q_lo: FloatArray, q_hi: FloatArray, lever: FloatArray,
                      a: float, dt: float) -> tuple[FloatArray, bool]:  # pragma: no cover
    """``v`` (rad/s), or, when its stop could leave the box (see :func:`_stop_fits_box`), the largest blend
    ``v_stop + λ (v − v_stop)`` whose stop provably fits, where ``v_stop`` is the braking step from ``v_prev``
    (proportional at the acceleration limit, capped before the joint limits): λ = 0 when none fits — that step
    continues the stop certified the cycle before, on the same joint-space segment.

    Both ends are within ``a·dt`` of ``v_prev`` (and within the joint braking caps), so every blend is too.
    """
    if _stop_fits_box(v, p0, J, lo, hi, lever, a, dt):
        return v, False
    peak = 0.0
    for k in range(v_prev.shape[0]):
        peak = max(peak, abs(v_prev[k]))
    v_stop = v_prev * (1.0 - min(1.0, a * dt / peak)) if peak > 0.0 else np.zeros_like(v_prev)
    v_stop, _ = _brake_before(v_stop, q, q_lo, q_hi, a, dt)
    if not _stop_fits_box(v_stop, p0, J, lo, hi, lever, a, dt):
        return v_stop, True
    lam_ok = 0.0
    lam_bad = 1.0
    for _ in range(_BLEND_STEPS):
        lam = 0.5 * (lam_ok + lam_bad)
        if _stop_fits_box(v_stop + lam * (v - v_stop), p0, J, lo, hi, lever, a, dt):
            lam_ok = lam
        else:
            lam_bad = lam
    return v_stop + lam_ok * (v - v_stop), True


def joint_levers_m(model: URModel) -> FloatArray:
    """For each joint, a bound (m) on the distance from its axis to the flange in any configuration:
    ``|a_j| + Σ_{i>j} (|a_i| + |d_i|)`` (standard DH: ``d_j`` runs along joint j's own axis)."""
    a = np.abs(np.asarray(model.a_m, dtype=np.float64))
    d = np.abs(np.asarray(model.d_m, dtype=np.float64))
    after = np.concatenate([np.cumsum((a + d)[::-1])[::-1][1:], [0.0]])
    levers: FloatArray = a + after
    return levers


def tcp_path_deviation_bound_m(levers_m: FloatArray, dq_rad: FloatArray, jacobian: FloatArray | None = None) -> float:
    """``M`` (m) such that the flange along the joint-space segment ``q + s·dq_rad`` (s ∈ [0, 1]) is within
    ``½ s² M`` of its first-order prediction ``p(q) + s·J(q)·dq_rad``: for any ``q`` when ``jacobian`` is None,
    else for the ``q`` whose Jacobian (6, 6) it is (a tighter bound).

    The second derivative of the flange position along the segment is Σ_j Σ_k dq_j dq_k ∂²p/∂q_j∂q_k, and
    ``∂²p/∂q_j∂q_k = ω_j × (ω_k × r_k)`` (j ≤ k, r_k from axis k to the flange) is at most the later joint's
    distance ρ to the flange: ``M = Σ_j Σ_k |dq_j| |dq_k| · ρ_max(j, k)``, with ρ bounded by ``levers_m`` or, given
    the Jacobian, by its value there plus what the later joints' travel can add.
    """
    dq = np.asarray(dq_rad, dtype=np.float64)
    lever = np.asarray(levers_m, dtype=np.float64)
    if jacobian is not None:
        lever = _levers_along(np.asarray(jacobian, dtype=np.float64), lever, dq)
    return float(_path_bound(dq, lever))


_compiled = [False]


def warm_up() -> None:
    """Compile (or load from numba's cache) the envelope's kernels now, so that no JIT time lands in a control cycle;
    every :class:`SafetyEnvelope` calls it when it is built."""
    if not _compiled[0]:
        z = np.zeros(6)
        _velocity_toward(z, z, True, z, np.ones(6), 1.0, 0.002)
        _brake_before(z, z, -np.ones(6), np.ones(6), 1.0, 0.002)
        _brake_before_box(np.ones(6), z, z, np.zeros(3), np.zeros((6, 6)), -np.ones(3), np.ones(3), -np.ones(6),
                          np.ones(6), np.ones(6), 1.0, 0.002)
        _compiled[0] = True


def joint_limits(robot: RobotConfig, model: URModel) -> tuple[FloatArray, FloatArray]:
    """Joint position limits (rad): the profile's ``q_min_deg`` / ``q_max_deg`` where given, else the model's."""
    lo = np.radians(robot.q_min_deg) if robot.q_min_deg is not None else model.q_min.copy()
    hi = np.radians(robot.q_max_deg) if robot.q_max_deg is not None else model.q_max.copy()
    lo = np.maximum(lo, model.q_min)
    hi = np.minimum(hi, model.q_max)
    if np.any(lo >= hi):
        raise SafetyError(f"robot joint limits are empty: q_min_deg {np.degrees(lo).round(1).tolist()} ≥ "
                          f"q_max_deg {np.degrees(hi).round(1).tolist()}", "fix robot.q_min_deg / robot.q_max_deg")
    return lo, hi


def model_with_robot_limits(robot: RobotConfig, model: URModel) -> URModel:
    """``model`` restricted to the profile's joint limits (what IK must respect)."""
    lo, hi = joint_limits(robot, model)
    return model.with_limits(lo, hi)


def joint_speed_limits(robot: RobotConfig, model: URModel) -> FloatArray:
    """Per-joint speed limits (rad/s): the lower of the model's nominal maxima and ``robot.max_joint_speed_rad_s``."""
    speeds: FloatArray = np.minimum(np.asarray(model.max_joint_speed_rad_s, dtype=np.float64),
                                    robot.max_joint_speed_rad_s)
    return speeds


def condition_number(J: FloatArray) -> float:
    """σ_max / σ_min of a (6, 6) Jacobian (inf when singular); see :func:`follow.kinematics.manipulability_condition`."""
    return manipulability_condition(J)


class SafetyEnvelope:
    """Filters joint setpoints into safe commands; see the module docstring for the order of checks.

    Args:
        config: the profile's safety section.
        robot: the robot section (control period, joint speed / acceleration limits, joint limits).
        model: the arm's kinematics.
    """

    def __init__(self, config: SafetyConfig, robot: RobotConfig, model: URModel) -> None:
        warm_up()
        self.config = config
        self.robot = robot
        self.model = model_with_robot_limits(robot, model)
        self.dt_s = robot.control_period_s
        lo, hi = joint_limits(robot, model)
        margin = min(config.joint_limit_margin_rad, float(np.min(hi - lo)) / 4)
        self.q_lo = lo + margin
        self.q_hi = hi - margin
        self.q_lo_hard = lo
        self.q_hi_hard = hi
        self.v_max_rad_s = joint_speed_limits(robot, model) * config.joint_velocity_fraction
        self.a_max_rad_s2 = robot.max_joint_accel_rad_s2 * config.joint_accel_fraction
        self.box_lo_m = np.asarray(config.workspace_min_m, dtype=np.float64)
        self.box_hi_m = np.asarray(config.workspace_max_m, dtype=np.float64)
        shrink = np.minimum(config.workspace_margin_m, (self.box_hi_m - self.box_lo_m) / 4)
        self.inner_lo_m = self.box_lo_m + shrink
        self.inner_hi_m = self.box_hi_m - shrink
        self.levers_m = joint_levers_m(model)
        self.lead_guard = LeadGuard(robot, config, self.model, self.v_max_rad_s)
        self.delay_estimator = DelayEstimator(self.dt_s)
        self.nominal_arm_delay_s = self.lead_guard.params.command_to_motion_s  # before identification, s
        self._fixed_delay_s = robot.arm_delay_s
        self._cycles_measured = 0
        self._identified_s: float | None = None
        self._delay_in_use_s = self.nominal_arm_delay_s if robot.arm_delay_s is None else float(robot.arm_delay_s)
        self.counts: dict[str, int] = dict.fromkeys(EVENT_KINDS, 0)
        self._active: set[str] = set()
        self._q = np.zeros(6)
        self._v = np.zeros(6)
        self._q_set_prev: FloatArray | None = None
        self._t_s = 0.0
        self._ready = False
        self._fk_cache: dict[bytes, FloatArray] = {}
        self._jac_cache: dict[bytes, tuple[FloatArray, float]] = {}

    # ------------------------------------------------------------ state
    @property
    def q_command_rad(self) -> FloatArray:
        """The last command (6,), rad."""
        return self._q.copy()

    def check_configuration(self, q_rad: FloatArray) -> None:
        """Raise :class:`SafetyError` naming the violation when ``q_rad`` is outside the envelope."""
        q = np.asarray(q_rad, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"joint configuration {q.tolist()} is not 6 finite values", "check the robot state")
        bad = np.flatnonzero((q < self.q_lo_hard) | (q > self.q_hi_hard))
        if bad.size:
            j = int(bad[0])
            raise SafetyError(f"joint {j + 1} at {math.degrees(q[j]):.1f}° is outside its limits "
                              f"[{math.degrees(self.q_lo_hard[j]):.1f}°, {math.degrees(self.q_hi_hard[j]):.1f}°]",
                              "move the arm inside its joint limits (or widen robot.q_min_deg / q_max_deg)")
        p = self.model.fk(q)[:3, 3]
        if np.any(p < self.box_lo_m - 1e-9) or np.any(p > self.box_hi_m + 1e-9):
            raise SafetyError(f"TCP {np.round(p, 3).tolist()} m is outside the workspace box "
                              f"{list(self.config.workspace_min_m)} … {list(self.config.workspace_max_m)} m",
                              "move the arm into the box or widen safety.workspace_min_m / workspace_max_m")

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Start from rest at ``q_rad`` (the robot's actual joints); :class:`SafetyError` if it is outside."""
        self.check_configuration(q_rad)
        self._q = np.array(q_rad, dtype=np.float64)
        self._v = np.zeros(6)
        self._q_set_prev = None
        self._t_s = t_s
        self._active = set()
        self.lead_guard.reset(self._q)
        self.delay_estimator.reset()
        self._cycles_measured = 0
        self._refresh_delay()
        self.lead_guard.set_command_to_motion_s(self._delay_in_use_s)
        self._ready = True

    # ------------------------------------------------------------ kinematics, memoised per configuration
    def _fk(self, q: FloatArray) -> FloatArray:
        """``model.fk(q)``, reused while ``q`` is bit-identical (the caller must not modify the result)."""
        key = q.tobytes()
        T = self._fk_cache.get(key)
        if T is None:
            if len(self._fk_cache) >= _CACHE_SIZE:
                self._fk_cache.clear()
            T = self.model.fk(q)
            self._fk_cache[key] = T
        return T

    def _jacobian_cond(self, q: FloatArray) -> tuple[FloatArray, float]:
        """``(model.jacobian(q), its condition number)``, reused while ``q`` is bit-identical."""
        key = q.tobytes()
        hit = self._jac_cache.get(key)
        if hit is None:
            if len(self._jac_cache) >= _CACHE_SIZE:
                self._jac_cache.clear()
            J = self.model.jacobian(q)
            hit = (J, condition_number(J))
            self._jac_cache[key] = hit
        return hit

    # ------------------------------------------------------------ the filter
    def _event(self, kind: str, detail: Detail, t_s: float, fired: list[SafetyEvent], now: set[str]) -> None:
        now.add(kind)
        self.counts[kind] += 1
        if kind not in self._active:
            fired.append(SafetyEvent(kind, detail(), t_s))

    @staticmethod
    def _inside_box(p: FloatArray, lo: FloatArray, hi: FloatArray) -> bool:
        return bool((p >= lo).all() and (p <= hi).all())

    def filter(self, q_setpoint_rad: FloatArray, t_s: float, last_target_t_s: float | None,
               q_measured_rad: FloatArray | None = None, qd_measured_rad_s: FloatArray | None = None) -> SafetyDecision:
        """The command for this cycle from the planner's setpoint.

        Args:
            q_setpoint_rad: the planner's joint setpoint (6,), rad (may be anything, NaN included).
            t_s: this cycle's time, s.
            last_target_t_s: when the last fresh target was perceived (None: none yet), s.
            q_measured_rad / qd_measured_rad_s: the arm's measured joints (6,), rad, and speeds (6,), rad/s, this
                cycle: with them the command's lead over the arm is bounded (:mod:`follow.lead_guard`), so the arm's
                own motion — not only the commands — stays under the TCP speed cap and the joint speed limits.
        """
        if not self._ready:
            raise SafetyError("the safety envelope was used before reset()", "call reset(q_actual, t) first")
        cfg = self.config
        dt = self.dt_s
        fired: list[SafetyEvent] = []
        now: set[str] = set()
        q_set = np.asarray(q_setpoint_rad, dtype=np.float64)
        target: FloatArray | None = None
        halted = False
        speed_scale = 1.0
        if q_set.shape != (6,) or not np.isfinite(q_set).all():
            self._event("nan_setpoint", lambda: "non-finite setpoint: decelerating to rest", t_s, fired, now)
            halted = True
        elif last_target_t_s is None or t_s - last_target_t_s > cfg.stale_target_s:
            def stale_detail() -> str:
                age = "none yet" if last_target_t_s is None else f"{t_s - last_target_t_s:.3f} s old"
                return f"no fresh target ({age}): decelerating to rest"

            self._event("stale_target_halt", stale_detail, t_s, fired, now)
            halted = True
        else:
            target = self._clamp_target(q_set, t_s, fired, now)
            if target is None:
                halted = True

        lead: LeadAssessment | None = None
        if q_measured_rad is not None and qd_measured_rad_s is not None:
            lead = self._lead_scale(q_measured_rad, qd_measured_rad_s, t_s, fired, now)
        if target is None:
            self._q_set_prev = None
            v_des = np.zeros(6)
            speed_scale = 0.0
        else:
            v_des, speed_scale = self._desired_velocity(target, t_s, fired, now)
            if lead is not None and lead.scale < 1.0:
                v_des = v_des * lead.scale
            if speed_scale == 0.0:
                halted = True

        # acceleration limit (direction of the change kept)
        dv = v_des - self._v
        ratio = float(np.abs(dv).max()) / (self.a_max_rad_s2 * dt)
        if ratio > 1.0:
            dv /= ratio
            if not halted:
                self._event("joint_accel_clamped", lambda: f"joint acceleration {ratio:.2f}× the limit scaled down",
                            t_s, fired, now)
        v_new = self._brake_before_limits(self._v + dv, t_s, fired, now)
        v_new = self._brake_before_box(v_new, t_s, fired, now)
        q_new = self._q + v_new * dt
        # the joint limits themselves are hard (braking above keeps the arm off them; this is the last resort)
        if (q_new < self.q_lo_hard).any() or (q_new > self.q_hi_hard).any():
            self._event("joint_position_clamped", lambda: "command at a hard joint limit: held", t_s, fired, now)
            q_new = np.clip(q_new, self.q_lo_hard, self.q_hi_hard)
            v_new = (q_new - self._q) / dt
        if lead is not None:
            q_new, v_new = self._bound_lead(q_new, v_new, lead, t_s, fired, now)
        p_new = self._fk(q_new)[:3, 3]
        if not self._inside_box(p_new, self.box_lo_m, self.box_hi_m):
            # brake as hard as the acceleration limit allows; hold only when even that command would leave the box
            peak = float(np.abs(self._v).max())
            v_stop = self._v * (1.0 - min(1.0, self.a_max_rad_s2 * dt / peak)) if peak > 0.0 else self._v
            q_stop = self._q + v_stop * dt
            braked = bool((q_stop >= self.q_lo_hard).all() and (q_stop <= self.q_hi_hard).all()
                          and self._inside_box(self._fk(q_stop)[:3, 3], self.box_lo_m, self.box_hi_m))
            self._event("workspace_hold", lambda: f"command TCP {np.round(p_new, 3).tolist()} m outside the box: "
                        + ("braking" if braked else "held"), t_s, fired, now)
            q_new, v_new = (q_stop, v_stop) if braked else (self._q.copy(), np.zeros(6))
        self._q = q_new
        self._v = v_new
        self._t_s = t_s
        self._active = now
        self.lead_guard.remember(q_new)
        if lead is not None:
            self._identify(q_new, np.asarray(q_measured_rad, dtype=np.float64))
        return SafetyDecision(q_new.copy(), fired, frozenset(now), halted, speed_scale)

    def _identify(self, q_sent_rad: FloatArray, q_measured_rad: FloatArray) -> None:
        """Feed the delay identification; every ``_DELAY_REFRESH_CYCLES`` take the newest delay (for the lead bound,
        and for :attr:`arm_delay_s` / :attr:`identified_delay_s`, which are read every cycle)."""
        self.delay_estimator.update(q_sent_rad, q_measured_rad)
        self._cycles_measured += 1
        if self._cycles_measured % _DELAY_REFRESH_CYCLES == 0:
            self._refresh_delay()

    def _refresh_delay(self) -> None:
        found = self.delay_estimator.delay_s
        self._identified_s = None if found is None else float(found)
        if self._fixed_delay_s is not None:
            self._delay_in_use_s = float(self._fixed_delay_s)
        else:
            self._delay_in_use_s = self.nominal_arm_delay_s if found is None else float(found)
            self.lead_guard.set_command_to_motion_s(self._delay_in_use_s)

    @property
    def identified_delay_s(self) -> float | None:
        """The arm's command → motion delay identified from its feedback (s), as of the last refresh (every
        ``_DELAY_REFRESH_CYCLES`` cycles), or None (see :attr:`follow.latency.DelayEstimator.status` for why)."""
        return self._identified_s

    @property
    def arm_delay_s(self) -> float:
        """The command → motion delay in use (s): ``robot.arm_delay_s`` when the profile fixes it, else the identified
        one, else the nominal servoJ delay (5 ms of transport + the lookahead)."""
        return self._delay_in_use_s

    def _lead_scale(self, q_measured_rad: FloatArray, qd_measured_rad_s: FloatArray, t_s: float,
                    fired: list[SafetyEvent], now: set[str]) -> LeadAssessment | None:
        """The lead guard's view of the current command (:meth:`follow.lead_guard.LeadGuard.speed_scale`); None for
        a malformed measurement (then the commands alone are bounded this cycle)."""
        q_m = np.asarray(q_measured_rad, dtype=np.float64)
        qd_m = np.asarray(qd_measured_rad_s, dtype=np.float64)
        if q_m.shape != (6,) or qd_m.shape != (6,) or not (np.isfinite(q_m).all() and np.isfinite(qd_m).all()):
            return None
        view = self.lead_guard.speed_scale(self._q, q_m, qd_m)
        if view.governed:
            self._event("measured_speed_governed", lambda: f"measured TCP speed {view.measured_tcp_speed_m_s:.3f} m/s "
                        f"near the cap {self.config.max_tcp_speed_m_s} m/s: lead bound lowered", t_s, fired, now)
        return view

    def _bound_lead(self, q_new: FloatArray, v_new: FloatArray, view: LeadAssessment, t_s: float,
                    fired: list[SafetyEvent], now: set[str]) -> tuple[FloatArray, FloatArray]:
        """The command pulled toward the predicted arm where its lead would still let the arm outrun the caps."""
        decision = self.lead_guard.limit(q_new, view)
        if not decision.limited:
            return q_new, v_new
        self._event("arm_lead_limited", lambda: f"command {decision.lead_m * 1e3:.1f} mm ahead of the arm at most: "
                    "held back so the arm's catch-up stays under the caps", t_s, fired, now)
        # held back toward the arm in one step: a deceleration toward where the arm will be, which the arm's own law
        # smooths; the arm's motion, not this command's, is what must stay within the limits
        q_out = np.clip(decision.q_command_rad, self.q_lo_hard, self.q_hi_hard)
        return q_out, (q_out - self._q) / self.dt_s

    def set_command_to_motion_s(self, delay_s: float) -> None:
        """The arm's command → motion delay (s), identified online or fixed by the profile (for the lead bound)."""
        self.lead_guard.set_command_to_motion_s(delay_s)

    def _brake_before_limits(self, v_rad_s: FloatArray, t_s: float, fired: list[SafetyEvent],
                             now: set[str]) -> FloatArray:
        """``v_rad_s`` with each joint no faster toward its hard limit than the braking speed from which a stop at the
        acceleration limit ends on the limit (so that whatever follows, a halt included, stays inside the limits).

        The cap shrinks by at most ``a·dt`` per cycle along such a stop, so lowering a speed to it never needs more
        than the acceleration limit.
        """
        v, capped = _brake_before(v_rad_s, self._q, self.q_lo_hard, self.q_hi_hard, float(self.a_max_rad_s2), self.dt_s)
        if capped:
            self._event("joint_position_clamped", lambda: "braking before a hard joint limit", t_s, fired, now)
        return v

    def _brake_before_box(self, v_rad_s: FloatArray, t_s: float, fired: list[SafetyEvent],
                          now: set[str]) -> FloatArray:
        """``v_rad_s``, slowed where needed so that a stop at the acceleration limit after this command keeps the TCP
        inside the workspace box (step 5 of the module docstring; see :func:`_brake_before_box`)."""
        q = self._q
        key = q.tobytes()
        hit = self._jac_cache.get(key)
        J = hit[0] if hit is not None else self.model.jacobian(q)
        v, braked = _brake_before_box(v_rad_s, self._v, q, self._fk(q)[:3, 3], J, self.box_lo_m, self.box_hi_m,
                                      self.q_lo_hard, self.q_hi_hard, self.levers_m, float(self.a_max_rad_s2),
                                      self.dt_s)
        if braked:
            self._event("workspace_brake", lambda: "braking before a face of the workspace box", t_s, fired, now)
        return v

    def _clamp_target(self, q_set: FloatArray, t_s: float, fired: list[SafetyEvent],
                      now: set[str]) -> FloatArray | None:
        """The setpoint inside the (shrunk) joint limits and workspace box; None when none is reachable."""
        target = q_set
        if (q_set < self.q_lo).any() or (q_set > self.q_hi).any():
            def clamp_detail() -> str:
                j = int(np.argmax(np.maximum(self.q_lo - q_set, q_set - self.q_hi)))
                return f"joint {j + 1} setpoint {math.degrees(q_set[j]):.1f}° clamped into its limits"

            self._event("joint_position_clamped", clamp_detail, t_s, fired, now)
            target = np.clip(q_set, self.q_lo, self.q_hi)
        T = self._fk(target)
        p = T[:3, 3]
        if not self._inside_box(p, self.inner_lo_m, self.inner_hi_m):
            p_in = np.clip(p, self.inner_lo_m, self.inner_hi_m)
            self._event("workspace", lambda: f"setpoint TCP {np.round(p, 3).tolist()} m clamped to "
                        f"{np.round(p_in, 3).tolist()} m", t_s, fired, now)
            T_in = T.copy()
            T_in[:3, 3] = p_in
            q_in = self.model.ik_nearest(T_in, target)
            if q_in is None or (q_in < self.q_lo).any() or (q_in > self.q_hi).any():
                self._event("workspace_unreachable", lambda: "clamped TCP has no IK inside the limits: decelerating",
                            t_s, fired, now)
                return None
            target = q_in
        return target

    def _desired_velocity(self, target: FloatArray, t_s: float, fired: list[SafetyEvent],
                          now: set[str]) -> tuple[FloatArray, float]:
        """Velocity toward ``target`` under the speed caps, and the singularity scale.

        The setpoint's own velocity (from the previous setpoint) is fed forward when it is a plausible velocity
        (within the joint speed limits); what remains — the gap between the last command and the last setpoint —
        is closed no faster than a braking curve allows, so a setpoint that stops is reached without overshoot and
        a setpoint stream that already respects the limits passes unchanged.
        """
        prev = self._q_set_prev
        v_des, scale_speed = _velocity_toward(target, target if prev is None else prev, prev is not None, self._q,
                                              self.v_max_rad_s, float(self.a_max_rad_s2), self.dt_s)
        self._q_set_prev = target
        if scale_speed == math.inf:
            return v_des, 1.0
        if scale_speed < 1.0:
            self._event("joint_velocity_clamped", lambda: f"joint speed {1 / scale_speed:.2f}× the limit scaled down",
                        t_s, fired, now)
            v_des = v_des * scale_speed
        J, cond = self._jacobian_cond(self._q)
        v_lin = J[:3] @ v_des
        v_tcp = math.sqrt(float(v_lin @ v_lin))
        cap = self.config.max_tcp_speed_m_s
        if v_tcp > cap:
            self._event("tcp_speed_clamped", lambda: f"TCP speed {v_tcp:.3f} m/s capped at {cap} m/s",
                        t_s, fired, now)
            v_des = v_des * (cap / v_tcp)
        speed_scale = self._singularity_scale(cond, v_des, t_s, fired, now)
        return v_des * speed_scale, speed_scale

    def _singularity_scale(self, cond: float, v_des: FloatArray, t_s: float, fired: list[SafetyEvent],
                           now: set[str]) -> float:
        """MoveIt Servo's scale from the condition number ``cond`` of the Jacobian at the last command."""
        cfg = self.config
        if cond <= cfg.singularity_slow_from:
            return 1.0
        step = v_des * self.dt_s
        norm = float(np.abs(step).max())
        if norm <= 0.0:
            return 1.0
        probe = self._q + step * (1e-3 / norm)  # a 1 mrad probe along the motion
        cond_ahead = self._jacobian_cond(probe)[1]
        if cond_ahead <= cond:
            return 1.0  # moving away from the singularity: full speed
        if cond >= cfg.singularity_halt_at:
            self._event("singularity_halt", lambda: f"Jacobian condition number {cond:.1f} ≥ {cfg.singularity_halt_at}: "
                        "halted", t_s, fired, now)
            return 0.0
        scale = (cfg.singularity_halt_at - cond) / (cfg.singularity_halt_at - cfg.singularity_slow_from)
        self._event("singularity_slow", lambda: f"Jacobian condition number {cond:.1f}: speed × {scale:.2f}",
                    t_s, fired, now)
        return float(scale)
