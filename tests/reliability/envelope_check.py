"""An independent checker of the safety envelope's promises, written from the profile alone (not from safety.py).

For a stream of joint commands sent every control period, starting at rest at ``q[0]``:

- every value finite;
- joints inside the position limits (the model's, narrowed by ``robot.q_min_deg`` / ``q_max_deg``);
- joint speed ``|Δq|/dt`` ≤ min(model nominal, ``robot.max_joint_speed_rad_s``) × ``joint_velocity_fraction``;
- joint acceleration ``|Δ²q|/dt²`` ≤ ``robot.max_joint_accel_rad_s2`` × ``joint_accel_fraction``;
- the TCP ``FK(q)`` inside the workspace box;
- the TCP speed ≤ ``max_tcp_speed_m_s``. The envelope caps the instantaneous TCP speed ``|J(q) q̇|``; the chord
  ``|FK(q + Δq) − FK(q)| / dt`` checked here differs from it by at most the Taylor remainder
  ``½ R (Σ|Δq_i|)² / dt`` (R bounds every distance from a joint axis to the TCP), and the Jacobian of the previous
  cycle by ``R · Σ|Δq_prev| · Σ|Δq|``; both are added to the tolerance.

A command the envelope *held back* toward a lagging arm it led too far (``arm_lead_limited``) is a step back toward
where the arm is: its speed and acceleration as a command are not the arm's, and are not checked; its position
promises are. For the arm itself — the measured joints, every control period — :func:`measured_violations`
checks the promises that matter on a lagging arm: joint speed ≤ its limit and TCP speed ≤ the cap, within 2 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow.kinematics import URModel, model_by_name
from follow.profile import Profile

REL_TOL = 1e-6  # relative tolerance of the speed / acceleration checks (floating point)
ABS_TOL = 1e-9


@dataclass(frozen=True)
class Promises:
    """The limits a profile promises, in SI units (rad, rad/s, rad/s², m, m/s)."""

    dt_s: float
    q_lo_rad: np.ndarray
    q_hi_rad: np.ndarray
    v_max_rad_s: np.ndarray
    a_max_rad_s2: float
    box_lo_m: np.ndarray
    box_hi_m: np.ndarray
    tcp_cap_m_s: float
    lever_m: float
    model: URModel

    @classmethod
    def of(cls, profile: Profile) -> Promises:
        """The promises of ``profile``."""
        robot, safety = profile.robot, profile.safety
        model = model_by_name(robot.model)
        lo = np.array(model.q_min, dtype=np.float64)
        hi = np.array(model.q_max, dtype=np.float64)
        if robot.q_min_deg is not None:
            lo = np.maximum(lo, np.radians(robot.q_min_deg))
        if robot.q_max_deg is not None:
            hi = np.minimum(hi, np.radians(robot.q_max_deg))
        v = np.minimum(np.asarray(model.max_joint_speed_rad_s, dtype=np.float64), robot.max_joint_speed_rad_s)
        lever = float(sum(abs(x) for x in model.a_m) + sum(abs(x) for x in model.d_m))
        return cls(robot.control_period_s, lo, hi, v * safety.joint_velocity_fraction,
                   robot.max_joint_accel_rad_s2 * safety.joint_accel_fraction,
                   np.asarray(safety.workspace_min_m, dtype=np.float64), np.asarray(safety.workspace_max_m, dtype=np.float64),
                   safety.max_tcp_speed_m_s, lever, model)

    @property
    def stop_cycles(self) -> int:
        """Control cycles enough to brake from the fastest allowed joint speed to rest."""
        return math.ceil(float(np.max(self.v_max_rad_s)) / (self.a_max_rad_s2 * self.dt_s)) + 1


MEASURED_TOL = 1.02  # the arm's measured speeds may exceed a limit by at most 2 %


def measured_violations(promises: Promises, q_measured_rad: np.ndarray) -> list[str]:
    """Every broken promise in the arm's measured joints ``q_measured_rad`` (N, 6), one row per control period:
    joint speed (chord per period) ≤ ``MEASURED_TOL`` × its limit, TCP chord speed ≤ ``MEASURED_TOL`` × the cap."""
    p = promises
    q = np.asarray(q_measured_rad, dtype=np.float64)
    if q.shape[0] < 2:
        return []
    out: list[str] = []
    v = np.diff(q, axis=0) / p.dt_s
    over_v = np.abs(v) > p.v_max_rad_s * MEASURED_TOL
    if over_v.any():
        i, j = np.argwhere(over_v)[0]
        out.append(f"arm joint {j + 1} measured speed {v[i, j]:.4f} rad/s > {MEASURED_TOL} × {p.v_max_rad_s[j]:.4f} "
                   f"at period {i + 1}")
    tcp = np.array([p.model.fk(qk)[:3, 3] for qk in q])
    speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / p.dt_s
    over = np.flatnonzero(speed > p.tcp_cap_m_s * MEASURED_TOL)
    if over.size:
        i = int(over[0])
        out.append(f"arm TCP measured speed {speed[i]:.4f} m/s > {MEASURED_TOL} × cap {p.tcp_cap_m_s} at period {i + 1}")
    return out


def violations(promises: Promises, q_rad: np.ndarray, held_back: set[int] | frozenset[int] = frozenset()) -> list[str]:
    """Every broken promise in the command stream ``q_rad`` (N, 6), which starts at rest at ``q_rad[0]``;
    ``held_back``: indices of commands held back toward a lagging arm (their speed and acceleration, and the
    acceleration of the command after them, are not checked)."""
    p = promises
    q = np.asarray(q_rad, dtype=np.float64)
    out: list[str] = []
    if not np.all(np.isfinite(q)):
        return [f"non-finite command at index {int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])}"]
    if q.shape[0] < 2:
        return out
    k = np.flatnonzero(((q < p.q_lo_rad) | (q > p.q_hi_rad)).any(axis=1))
    if k.size:
        out.append(f"joint limits broken at command {int(k[0])}: {q[k[0]].round(4).tolist()}")
    dq = np.diff(q, axis=0)
    v = dq / p.dt_s
    excused = np.zeros(len(v), dtype=bool)  # row i of v is the step into command i + 1
    for k in held_back:
        for i in (k - 1, k):
            if 0 <= i < len(v):
                excused[i] = True
    over_v = (np.abs(v) > p.v_max_rad_s * (1 + REL_TOL) + ABS_TOL) & ~excused[:, None]
    if over_v.any():
        i, j = np.argwhere(over_v)[0]
        out.append(f"joint {j + 1} speed {v[i, j]:.6f} rad/s > {p.v_max_rad_s[j]:.6f} at command {i + 1}")
    a = _accel(p, v)
    over_a = (np.abs(a) > p.a_max_rad_s2 * (1 + REL_TOL) + ABS_TOL / p.dt_s) & ~excused[:, None]
    if over_a.any():
        i, j = np.argwhere(over_a)[0]
        out.append(f"joint {j + 1} acceleration {a[i, j]:.4f} rad/s² > {p.a_max_rad_s2:.4f} at command {i + 1}")
    tcp = np.array([p.model.fk(qk)[:3, 3] for qk in q])
    outside = np.flatnonzero(((tcp < p.box_lo_m - 1e-9) | (tcp > p.box_hi_m + 1e-9)).any(axis=1))
    if outside.size:
        out.append(f"TCP {tcp[outside[0]].round(4).tolist()} m outside the workspace box at command {int(outside[0])}")
    speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / p.dt_s
    step = np.abs(dq).sum(axis=1)
    step_prev = np.concatenate([[0.0], step[:-1]])
    tol = p.tcp_cap_m_s * REL_TOL + p.lever_m * (0.5 * step**2 + step * step_prev) / p.dt_s + ABS_TOL
    over_tcp = np.flatnonzero((speed > p.tcp_cap_m_s + tol) & ~excused)
    if over_tcp.size:
        i = int(over_tcp[0])
        out.append(f"TCP speed {speed[i]:.4f} m/s > cap {p.tcp_cap_m_s} (+{tol[i]:.4f}) at command {i + 1}")
    return out


def first_moving_after(q_rad: np.ndarray, t_s: np.ndarray, deadline_s: float) -> int | None:
    """Index of the first command at or after ``deadline_s`` that still moves (differs from the one before)."""
    q = np.asarray(q_rad)
    for k in range(1, len(q)):
        if t_s[k] >= deadline_s and np.any(q[k] != q[k - 1]):
            return k
    return None


def _accel(p: Promises, v: np.ndarray) -> np.ndarray:
    v_prev = np.vstack([np.zeros((1, 6)), v[:-1]])
    return np.asarray((v - v_prev) / p.dt_s)
