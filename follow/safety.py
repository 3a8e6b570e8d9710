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

With the arm's measured state, the command's lead over the arm is bounded too (:mod:`follow.lead_guard`: its speed
scale joins step 3, its pull toward the predicted arm follows step 4).

Events are reported on their rising edge (the first cycle a kind becomes active), and counted per kind in
:attr:`SafetyEnvelope.counts`; an event's detail text is only built on that rising edge. The arithmetic of a cycle is
one compiled call (:func:`follow.safety_kernels.filter_cycle`); this class holds the configuration, the state and the
texts. Pure: numpy, numba and the kinematics.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from follow import safety_kernels as kernels
from follow.errors import SafetyError
from follow.frames import FloatArray
from follow.kinematics import URModel, manipulability_condition
from follow.latency import DelayEstimator
from follow.lead_guard import LeadGuard
from follow.profile import RobotConfig, SafetyConfig
from follow.safety_kernels import EVENT_KINDS

_DELAY_REFRESH_CYCLES = 25  # how often the lead bound takes the newest identified delay (50 ms at 500 Hz)


@dataclass
class SafetyEvent:
    """Something the envelope clamped or refused. ``kind`` is one of :data:`EVENT_KINDS`."""

    kind: str
    detail: str
    t_s: float = 0.0


class EventCounts(Mapping[str, int]):
    """A live, read-only view of the envelope's event counts: kind (one of :data:`EVENT_KINDS`) → times raised."""

    def __init__(self, hits: NDArray[np.int64]) -> None:
        self._hits = hits

    def __getitem__(self, kind: str) -> int:
        return int(self._hits[_KIND_INDEX[kind]])

    def __iter__(self) -> Iterator[str]:
        return iter(EVENT_KINDS)

    def __len__(self) -> int:
        return len(EVENT_KINDS)


_KIND_INDEX = {kind: i for i, kind in enumerate(EVENT_KINDS)}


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
        lever = kernels.levers_along(np.asarray(jacobian, dtype=np.float64), lever, dq)
    return float(kernels.path_bound(dq, lever))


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
        self._active: frozenset[str] = frozenset()
        self._t_s = 0.0
        self._ready = False
        # what the compiled cycle reads and writes (layouts: follow.safety_kernels)
        k = kernels
        self._cfg = np.zeros(k.CFG_SIZE)
        for offset, values in ((k.C_Q_LO, self.q_lo), (k.C_Q_HI, self.q_hi), (k.C_QH_LO, lo), (k.C_QH_HI, hi),
                               (k.C_V_MAX, self.v_max_rad_s), (k.C_LEVER, self.levers_m), (k.C_BOX_LO, self.box_lo_m),
                               (k.C_BOX_HI, self.box_hi_m), (k.C_IN_LO, self.inner_lo_m), (k.C_IN_HI, self.inner_hi_m)):
            self._cfg[offset:offset + len(values)] = values
        self._cfg[k.C_A_MAX:] = (self.a_max_rad_s2, self.dt_s, config.stale_target_s, config.max_tcp_speed_m_s,
                                 config.singularity_slow_from, config.singularity_halt_at)
        self._dh = self.model.dh_table
        self._st = np.zeros(k.ST_SIZE)
        self._hits = np.zeros(len(EVENT_KINDS), dtype=np.int64)
        self._counts = EventCounts(self._hits)
        self._order = np.zeros(k.MAX_EVENTS, dtype=np.int64)
        self._info = np.zeros(k.INFO_SIZE)
        self._no_measurement = np.zeros(6)
        self._compile_cycle()

    # ------------------------------------------------------------ state
    @property
    def q_command_rad(self) -> FloatArray:
        """The last command (6,), rad."""
        return self._st[kernels.S_Q:kernels.S_Q + 6].copy()

    @property
    def counts(self) -> EventCounts:
        """How many times each kind of :data:`EVENT_KINDS` was raised since the envelope was built (every cycle it is
        active counts, and a check that raises it twice in a cycle counts twice); a live view."""
        return self._counts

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
        q = np.array(q_rad, dtype=np.float64)
        self._st[:] = 0.0
        self._st[kernels.S_Q:kernels.S_Q + 6] = q
        self._t_s = t_s
        self._active = frozenset()
        self.lead_guard.reset(q)
        self.delay_estimator.reset()
        self._cycles_measured = 0
        self._refresh_delay()
        self.lead_guard.set_command_to_motion_s(self._delay_in_use_s)
        self._ready = True

    def _compile_cycle(self) -> None:
        """Compile (or load from numba's cache) the cycle now, so that no JIT time lands in a control cycle: one cycle
        on scratch copies of this envelope's own arrays (from rest at q = 0, with a measurement)."""
        guard = self.lead_guard
        z = np.zeros(6)
        kernels.filter_cycle(self._cfg, self._dh, self._st.copy(), z, 0.0, 0.0, z, z, True, guard.history.copy(),
                             guard.kernel_params().copy(), guard.joint_bound, self._order.copy(), self._hits.copy(),
                             self._info.copy())

    # ------------------------------------------------------------ the filter
    def filter(self, q_setpoint_rad: FloatArray, t_s: float, last_target_t_s: float | None,
               q_measured_rad: FloatArray | None = None, qd_measured_rad_s: FloatArray | None = None) -> SafetyDecision:
        """The command for this cycle from the planner's setpoint (one call of the compiled cycle,
        :func:`follow.safety_kernels.filter_cycle`).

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
        q_set = np.ascontiguousarray(q_setpoint_rad, dtype=np.float64)
        if q_set.shape != (6,):
            q_set = np.full(6, np.nan)  # malformed: handled as a non-finite setpoint
        q_m, qd_m = self._no_measurement, self._no_measurement
        measured = False
        if q_measured_rad is not None and qd_measured_rad_s is not None:
            q_m = np.ascontiguousarray(q_measured_rad, dtype=np.float64)
            qd_m = np.ascontiguousarray(qd_measured_rad_s, dtype=np.float64)
            measured = q_m.shape == (6,) and qd_m.shape == (6,)
            if not measured:
                q_m, qd_m = self._no_measurement, self._no_measurement
        guard = self.lead_guard
        n, halted, speed_scale, assessed = kernels.filter_cycle(
            self._cfg, self._dh, self._st, q_set, t_s, math.nan if last_target_t_s is None else last_target_t_s,
            q_m, qd_m, measured, guard.history, guard.kernel_params(), guard.joint_bound, self._order, self._hits,
            self._info)
        q_new = self._st[kernels.S_Q:kernels.S_Q + 6].copy()
        self._t_s = t_s
        guard.remember(q_new)
        if assessed:
            self._identify(q_new, q_m)
        if not n:
            self._active = frozenset()
            return SafetyDecision(q_new, [], self._active, bool(halted), float(speed_scale))
        fired: list[SafetyEvent] = []
        codes = self._order[:n].tolist()
        now = frozenset(EVENT_KINDS[code >> 2] for code in codes)
        for code in codes:
            kind = EVENT_KINDS[code >> 2]
            if kind not in self._active:  # a rising edge: only then is the text built
                fired.append(SafetyEvent(kind, self._detail(code >> 2, code & 3, q_set, t_s, last_target_t_s), t_s))
        self._active = now
        return SafetyDecision(q_new, fired, now, bool(halted), float(speed_scale))

    def _detail(self, kind: int, variant: int, q_set: FloatArray, t_s: float, last_target_t_s: float | None) -> str:
        """What an event did, in words, from the numbers the cycle left in ``_info``."""
        k, info = kernels, self._info
        if kind == k.E_NAN:
            return "non-finite setpoint: decelerating to rest"
        if kind == k.E_STALE:
            age = "none yet" if last_target_t_s is None else f"{t_s - last_target_t_s:.3f} s old"
            return f"no fresh target ({age}): decelerating to rest"
        if kind == k.E_JOINT:
            if variant == k.JOINT_SETPOINT:
                j = int(np.argmax(np.maximum(self.q_lo - q_set, q_set - self.q_hi)))
                return f"joint {j + 1} setpoint {math.degrees(q_set[j]):.1f}° clamped into its limits"
            return "braking before a hard joint limit" if variant == k.JOINT_BRAKING else "command at a hard joint limit: held"
        if kind == k.E_WORKSPACE:
            p, p_in = info[k.I_SETPOINT_P:k.I_SETPOINT_P + 3], info[k.I_CLAMPED_P:k.I_CLAMPED_P + 3]
            return f"setpoint TCP {np.round(p, 3).tolist()} m clamped to {np.round(p_in, 3).tolist()} m"
        if kind == k.E_UNREACHABLE:
            return "clamped TCP has no IK inside the limits: decelerating"
        if kind == k.E_HOLD:
            p_new = info[k.I_COMMAND_P:k.I_COMMAND_P + 3]
            return (f"command TCP {np.round(p_new, 3).tolist()} m outside the box: "
                    + ("braking" if info[k.I_HOLD_BRAKED] else "held"))
        if kind == k.E_BRAKE:
            return "braking before a face of the workspace box"
        if kind == k.E_JOINT_VEL:
            return f"joint speed {info[k.I_JOINT_SPEED_RATIO]:.2f}× the limit scaled down"
        if kind == k.E_ACCEL:
            return f"joint acceleration {info[k.I_ACCEL_RATIO]:.2f}× the limit scaled down"
        if kind == k.E_TCP:
            return f"TCP speed {info[k.I_TCP_SPEED]:.3f} m/s capped at {self.config.max_tcp_speed_m_s} m/s"
        if kind == k.E_SING_SLOW:
            return f"Jacobian condition number {info[k.I_COND]:.1f}: speed × {info[k.I_SING_SCALE]:.2f}"
        if kind == k.E_SING_HALT:
            return f"Jacobian condition number {info[k.I_COND]:.1f} ≥ {self.config.singularity_halt_at}: halted"
        if kind == k.E_LEAD:
            return (f"command {info[k.I_LEAD_M] * 1e3:.1f} mm ahead of the arm at most: held back so the arm's "
                    "catch-up stays under the caps")
        return (f"measured TCP speed {info[k.I_MEASURED_SPEED]:.3f} m/s near the cap {self.config.max_tcp_speed_m_s} "
                "m/s: lead bound lowered")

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

    def set_command_to_motion_s(self, delay_s: float) -> None:
        """The arm's command → motion delay (s), identified online or fixed by the profile (for the lead bound)."""
        self.lead_guard.set_command_to_motion_s(delay_s)
