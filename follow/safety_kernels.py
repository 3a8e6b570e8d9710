"""The safety envelope's arithmetic, compiled: one :func:`filter_cycle` call per control cycle.

:class:`follow.safety.SafetyEnvelope` owns the configuration, the state and the event texts; everything it computes
every cycle runs here, in one numba kernel, so a cycle costs one call from Python instead of some sixty numpy, pinocchio
and kernel calls: ≈ 50 µs a cycle against ≈ 140–230 µs for the Python form it replaced, with the same commands to
1e-14 rad and the same events (``python -m bench planning`` times it; the control loop's CPU share, which this
serves, is ``python -m bench live``'s). The order of the checks is the one :mod:`follow.safety` documents.

Forward kinematics and Jacobians here are the DH kernels of :mod:`follow.kinematics` (compiled code cannot call
pinocchio); they agree with pinocchio's within 1e-15 m (``tests/unit/test_kinematics_runtime.py``).

Layouts, shared with :mod:`follow.safety` through the named offsets below:

* ``cfg`` (float64): soft and hard joint limits (rad), joint speed limits (rad/s), joint levers (m), the workspace box
  and the box shrunk by its margin (m), then the scalars: acceleration limit (rad/s²), period (s), stale-target time
  (s), TCP speed cap (m/s), singularity slow-from and halt-at condition numbers.
* ``st`` (float64): the last command (rad) and its velocity (rad/s), the previous setpoint (rad) and whether there is
  one, the configuration whose condition number is cached and that number.
* events: each one is a code ``kind · 4 + variant`` (``kind`` indexes :data:`EVENT_KINDS`) appended to ``order`` in
  the order the checks raise them; ``hits`` counts them per kind (run totals); ``info`` carries the numbers their texts
  quote (offsets ``I_*``).

Pure: numpy, numba and the kinematics kernels.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from follow.frames import FloatArray
from follow.kinematics import _cond_kernel, _fk_kernel, _ik_nearest_kernel, _jacobian_kernel
from follow.lead_guard import _assess, _ratio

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
(E_NAN, E_STALE, E_JOINT, E_WORKSPACE, E_UNREACHABLE, E_HOLD, E_BRAKE, E_JOINT_VEL, E_ACCEL, E_TCP, E_SING_SLOW,
 E_SING_HALT, E_LEAD, E_GOVERNED) = range(len(EVENT_KINDS))
# variants of joint_position_clamped: the setpoint clamped into the soft limits; braking before a hard limit; a
# command at a hard limit held
JOINT_SETPOINT, JOINT_BRAKING, JOINT_HELD = range(3)
MAX_EVENTS = 32  # room in ``order``: a cycle raises at most a dozen

# cfg offsets (6-vectors, then 3-vectors, then scalars)
C_Q_LO, C_Q_HI, C_QH_LO, C_QH_HI, C_V_MAX, C_LEVER = 0, 6, 12, 18, 24, 30
C_BOX_LO, C_BOX_HI, C_IN_LO, C_IN_HI = 36, 39, 42, 45
C_A_MAX, C_DT, C_STALE, C_CAP, C_SLOW, C_HALT = 48, 49, 50, 51, 52, 53
CFG_SIZE = 54
# st offsets
S_Q, S_V, S_Q_SET_PREV, S_HAS_PREV, S_COND_Q, S_COND, S_HAS_COND = 0, 6, 12, 18, 19, 25, 26
ST_SIZE = 27
# info offsets: the numbers the event texts quote
(I_ACCEL_RATIO, I_JOINT_SPEED_RATIO, I_TCP_SPEED, I_COND, I_SING_SCALE, I_LEAD_M, I_MEASURED_SPEED,
 I_HOLD_BRAKED) = range(8)
I_SETPOINT_P, I_CLAMPED_P, I_COMMAND_P = 8, 11, 14  # 3-vectors, m
INFO_SIZE = 17

_BOX_SLACK_M = 1e-12  # what the box-braking bound keeps in hand for floating point, m
_BLEND_STEPS = 16  # bisection steps of the braking blend (resolution 2⁻¹⁶ of the velocity change)


@numba.njit(cache=True)
def _velocity_toward(target: FloatArray, q_set_prev: FloatArray, has_prev: bool, q: FloatArray,
                     v_max: FloatArray, a: float, dt: float) -> tuple[FloatArray, float]:  # pragma: no cover
    """The closing velocity toward ``target`` (rad/s) and the joint speed scale it needs (≥ 1: within the limits;
    inf: at rest): the setpoint's own velocity fed forward when plausible, plus the gap closed no faster than a
    braking curve allows."""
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
def path_bound(dq: FloatArray, lever: FloatArray) -> float:  # pragma: no cover
    """``M`` of :func:`follow.safety.tcp_path_deviation_bound_m`: Σ_j Σ_k |Δq_j| |Δq_k| R_max(j,k), m."""
    total = 0.0
    before = 0.0
    for k in range(dq.shape[0]):
        d = abs(dq[k])
        total += lever[k] * d * (d + 2.0 * before)
        before += d
    return total


@numba.njit(cache=True)
def levers_along(J: FloatArray, lever: FloatArray, dq: FloatArray) -> FloatArray:  # pragma: no cover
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
    bend = 0.5 * path_bound(dq, levers_along(J, lever, dq)) + _BOX_SLACK_M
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


@numba.njit(cache=True)
def _raise(kind: int, variant: int, order: NDArray[np.int64], hits: NDArray[np.int64], n: int) -> int:  # pragma: no cover
    """Note one event (see the module docstring); returns the new number of events this cycle."""
    hits[kind] += 1
    if n < order.shape[0]:
        order[n] = kind * 4 + variant
        return n + 1
    return n


@numba.njit(cache=True)
def _inside(p: FloatArray, cfg: FloatArray, lo: int, hi: int) -> bool:  # pragma: no cover
    """Whether ``p`` (3,) lies in the box ``cfg[lo:lo+3]`` … ``cfg[hi:hi+3]`` (a loop: numba compiles no ``all()``
    of a generator)."""
    for i in range(3):  # noqa: SIM110
        if not (p[i] >= cfg[lo + i] and p[i] <= cfg[hi + i]):
            return False
    return True


@numba.njit(cache=True)
def _outside_joints(q: FloatArray, cfg: FloatArray, lo: int, hi: int) -> bool:  # pragma: no cover
    """Whether any joint of ``q`` (6,) is outside ``cfg[lo:lo+6]`` … ``cfg[hi:hi+6]``."""
    for i in range(6):  # noqa: SIM110
        if q[i] < cfg[lo + i] or q[i] > cfg[hi + i]:
            return True
    return False


@numba.njit(cache=True)
def _clip_joints(q: FloatArray, cfg: FloatArray, lo: int, hi: int) -> FloatArray:  # pragma: no cover
    """``q`` (6,) clipped into ``cfg[lo:lo+6]`` … ``cfg[hi:hi+6]``, as ``np.clip`` would."""
    out = np.empty(6)
    for i in range(6):
        out[i] = min(max(q[i], cfg[lo + i]), cfg[hi + i])
    return out


@numba.njit(cache=True)
def _condition_at(q: FloatArray, J: FloatArray, st: FloatArray) -> float:  # pragma: no cover
    """The condition number of ``J`` = J(``q``), reused while ``q`` is bit-identical (an arm at rest)."""
    if st[S_HAS_COND] == 1.0:
        same = True
        for i in range(6):
            if st[S_COND_Q + i] != q[i]:
                same = False
                break
        if same:
            return float(st[S_COND])
    c = _cond_kernel(J)
    st[S_COND_Q:S_COND_Q + 6] = q
    st[S_COND] = c
    st[S_HAS_COND] = 1.0
    return c


@numba.njit(cache=True)
def _clamp_target(q_set: FloatArray, cfg: FloatArray, dh: FloatArray, order: NDArray[np.int64],
                  hits: NDArray[np.int64], info: FloatArray, n: int) -> tuple[FloatArray, bool, int]:  # pragma: no cover
    """The setpoint inside the soft joint limits and the shrunk box: (target, found, events so far)."""
    target = q_set
    if _outside_joints(q_set, cfg, C_Q_LO, C_Q_HI):
        n = _raise(E_JOINT, JOINT_SETPOINT, order, hits, n)
        target = _clip_joints(q_set, cfg, C_Q_LO, C_Q_HI)
    T = _fk_kernel(dh[0], dh[1], dh[2], target)
    p = T[:3, 3]
    if _inside(p, cfg, C_IN_LO, C_IN_HI):
        return target, True, n
    for i in range(3):
        info[I_SETPOINT_P + i] = p[i]
        info[I_CLAMPED_P + i] = min(max(p[i], cfg[C_IN_LO + i]), cfg[C_IN_HI + i])
    n = _raise(E_WORKSPACE, 0, order, hits, n)
    T_in = T.copy()
    T_in[:3, 3] = info[I_CLAMPED_P:I_CLAMPED_P + 3]
    q_in, ok = _ik_nearest_kernel(dh[0], dh[1], cfg[C_QH_LO:C_QH_LO + 6], cfg[C_QH_HI:C_QH_HI + 6], T_in, target)
    if not ok or _outside_joints(q_in, cfg, C_Q_LO, C_Q_HI):
        n = _raise(E_UNREACHABLE, 0, order, hits, n)
        return target, False, n
    return q_in, True, n


@numba.njit(cache=True)
def filter_cycle(cfg: FloatArray, dh: FloatArray, st: FloatArray, q_set: FloatArray, t_s: float,
                 last_target_t_s: float, q_m: FloatArray, qd_m: FloatArray, has_measurement: bool,
                 history: FloatArray, lead_params: FloatArray, lead_joint_bound: FloatArray,
                 order: NDArray[np.int64], hits: NDArray[np.int64],
                 info: FloatArray) -> tuple[int, bool, float, bool]:  # pragma: no cover
    """One cycle of :meth:`follow.safety.SafetyEnvelope.filter`: the command is left in ``st[S_Q:S_Q + 6]``.

    ``last_target_t_s`` is NaN when no target came yet; ``dh`` rows d, a, alpha (m, m, rad) of the limited model;
    ``history`` / ``lead_params`` / ``lead_joint_bound`` are the lead guard's (:class:`follow.lead_guard.LeadGuard`).
    Returns (events raised, halted, singularity speed scale, whether the lead was assessed).
    """
    n = 0
    a_max, dt = cfg[C_A_MAX], cfg[C_DT]
    q = st[S_Q:S_Q + 6].copy()
    v = st[S_V:S_V + 6].copy()
    halted = False
    has_target = False
    target = q_set
    finite = True
    for i in range(6):
        if not math.isfinite(q_set[i]):
            finite = False
    if not finite:
        n = _raise(E_NAN, 0, order, hits, n)
        halted = True
    elif math.isnan(last_target_t_s) or t_s - last_target_t_s > cfg[C_STALE]:
        n = _raise(E_STALE, 0, order, hits, n)
        halted = True
    else:
        target, has_target, n = _clamp_target(q_set, cfg, dh, order, hits, info, n)
        if not has_target:
            halted = True

    # the lead guard's view of the last command
    lead = has_measurement
    if lead:
        for i in range(6):
            if not (math.isfinite(q_m[i]) and math.isfinite(qd_m[i])):
                lead = False
    lead_scale, q_p, J_p, bound_tcp = 1.0, q, np.zeros((6, 6)), 0.0
    if lead:
        lead_scale, q_p, J_p, v_meas, bound_tcp, governed = _assess(q, q_m, qd_m, history, dh, cfg[C_V_MAX:C_V_MAX + 6],
                                                                    lead_params)
        if governed:
            info[I_MEASURED_SPEED] = v_meas
            n = _raise(E_GOVERNED, 0, order, hits, n)

    J = _jacobian_kernel(dh[0], dh[1], dh[2], q)
    speed_scale = 0.0
    if not has_target:
        st[S_HAS_PREV] = 0.0
        v_des = np.zeros(6)
    else:
        # velocity toward the target under the joint speed limits, the TCP cap and the singularity scaling
        v_des, scale_speed = _velocity_toward(target, st[S_Q_SET_PREV:S_Q_SET_PREV + 6], st[S_HAS_PREV] == 1.0, q,
                                              cfg[C_V_MAX:C_V_MAX + 6], a_max, dt)
        st[S_Q_SET_PREV:S_Q_SET_PREV + 6] = target
        st[S_HAS_PREV] = 1.0
        speed_scale = 1.0
        if scale_speed != math.inf:
            if scale_speed < 1.0:
                info[I_JOINT_SPEED_RATIO] = 1.0 / scale_speed
                n = _raise(E_JOINT_VEL, 0, order, hits, n)
                v_des = v_des * scale_speed
            cond = _condition_at(q, J, st)
            v_tcp2 = 0.0
            for r in range(3):
                lin = 0.0
                for k in range(6):
                    lin += J[r, k] * v_des[k]
                v_tcp2 += lin * lin
            v_tcp = math.sqrt(v_tcp2)
            cap = cfg[C_CAP]
            if v_tcp > cap:
                info[I_TCP_SPEED] = v_tcp
                n = _raise(E_TCP, 0, order, hits, n)
                v_des = v_des * (cap / v_tcp)
            # MoveIt Servo's scale, only when moving toward the singularity
            if cond > cfg[C_SLOW]:
                step = v_des * dt
                norm = 0.0
                for k in range(6):
                    norm = max(norm, abs(step[k]))
                if norm > 0.0:
                    probe = q + step * (1e-3 / norm)  # a 1 mrad probe along the motion
                    cond_ahead = _cond_kernel(_jacobian_kernel(dh[0], dh[1], dh[2], probe))
                    if cond_ahead > cond:
                        info[I_COND] = cond
                        if cond >= cfg[C_HALT]:
                            n = _raise(E_SING_HALT, 0, order, hits, n)
                            speed_scale = 0.0
                        else:
                            speed_scale = (cfg[C_HALT] - cond) / (cfg[C_HALT] - cfg[C_SLOW])
                            info[I_SING_SCALE] = speed_scale
                            n = _raise(E_SING_SLOW, 0, order, hits, n)
            v_des = v_des * speed_scale
        if lead and lead_scale < 1.0:
            v_des = v_des * lead_scale
        if speed_scale == 0.0:
            halted = True

    # acceleration limit (direction of the change kept)
    dv = v_des - v
    peak = 0.0
    for k in range(6):
        peak = max(peak, abs(dv[k]))
    ratio = peak / (a_max * dt)
    if ratio > 1.0:
        dv /= ratio
        if not halted:
            info[I_ACCEL_RATIO] = ratio
            n = _raise(E_ACCEL, 0, order, hits, n)
    v_new, capped = _brake_before(v + dv, q, cfg[C_QH_LO:C_QH_LO + 6], cfg[C_QH_HI:C_QH_HI + 6], a_max, dt)
    if capped:
        n = _raise(E_JOINT, JOINT_BRAKING, order, hits, n)
    p0 = _fk_kernel(dh[0], dh[1], dh[2], q)[:3, 3].copy()
    v_new, braked = _brake_before_box(v_new, v, q, p0, J, cfg[C_BOX_LO:C_BOX_LO + 3], cfg[C_BOX_HI:C_BOX_HI + 3],
                                      cfg[C_QH_LO:C_QH_LO + 6], cfg[C_QH_HI:C_QH_HI + 6], cfg[C_LEVER:C_LEVER + 6],
                                      a_max, dt)
    if braked:
        n = _raise(E_BRAKE, 0, order, hits, n)
    q_new = q + v_new * dt
    # the joint limits themselves are hard (braking above keeps the arm off them; this is the last resort)
    if _outside_joints(q_new, cfg, C_QH_LO, C_QH_HI):
        n = _raise(E_JOINT, JOINT_HELD, order, hits, n)
        q_new = _clip_joints(q_new, cfg, C_QH_LO, C_QH_HI)
        v_new = (q_new - q) / dt
    if lead:
        # the command pulled toward the predicted arm where its lead would still let the arm outrun the caps
        lead_ratio, lead_m = _ratio(q_new, q_p, J_p, bound_tcp, lead_joint_bound)
        if lead_ratio > 1.0:
            info[I_LEAD_M] = lead_m / lead_ratio
            n = _raise(E_LEAD, 0, order, hits, n)
            q_new = _clip_joints(q_p + (q_new - q_p) / lead_ratio, cfg, C_QH_LO, C_QH_HI)
            v_new = (q_new - q) / dt
    p_new = _fk_kernel(dh[0], dh[1], dh[2], q_new)[:3, 3]
    if not _inside(p_new, cfg, C_BOX_LO, C_BOX_HI):
        # brake as hard as the acceleration limit allows; hold only when even that command would leave the box
        peak = 0.0
        for k in range(6):
            peak = max(peak, abs(v[k]))
        v_stop = v * (1.0 - min(1.0, a_max * dt / peak)) if peak > 0.0 else v
        q_stop = q + v_stop * dt
        stop_ok = (not _outside_joints(q_stop, cfg, C_QH_LO, C_QH_HI)
                   and _inside(_fk_kernel(dh[0], dh[1], dh[2], q_stop)[:3, 3], cfg, C_BOX_LO, C_BOX_HI))
        info[I_COMMAND_P:I_COMMAND_P + 3] = p_new
        info[I_HOLD_BRAKED] = 1.0 if stop_ok else 0.0
        n = _raise(E_HOLD, 0, order, hits, n)
        if stop_ok:
            q_new, v_new = q_stop, v_stop
        else:
            q_new, v_new = q.copy(), np.zeros(6)
    st[S_Q:S_Q + 6] = q_new
    st[S_V:S_V + 6] = v_new
    return n, halted, speed_scale, lead
