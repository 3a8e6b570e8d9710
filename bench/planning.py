"""Kinematics and planning benchmarks: FK / Jacobian (pinocchio, used, vs our numba kernels vs numpy), IK, planner and
envelope cycles.

Every figure is µs per call (median, p95) over many calls after a warm-up (numba's JIT and caches excluded). The FK
and Jacobian ratios are against ``URModel.fk`` / ``URModel.jacobian`` (pinocchio behind a pool of scratch Data, the
run-time path) measured in the same run; "pinocchio bare" is the same library call on one Data with no pool and no
input conversion, i.e. what the wrapper costs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from rich.console import Console
from rich.table import Table

from follow.kinematics import UR5, fk_numba, jacobian_numba, warm_up
from follow.planning import make_planner
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import SafetyEnvelope

ROBOT = RobotConfig()
SAFETY = SafetyConfig()
Q0 = np.radians(ROBOT.q_start_deg)


def _time_us(fn: Callable[[], object], n: int, repeat: int = 7) -> tuple[float, float]:
    """Median and p95 of the per-call time (µs) over ``repeat`` batches of ``n`` calls."""
    for _ in range(min(n, 200)):
        fn()
    per_call = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        per_call.append((time.perf_counter() - t0) / n * 1e6)
    arr = np.array(per_call)
    return float(np.median(arr)), float(np.percentile(arr, 95))


def _dh_numpy(th: float, d: float, a: float, al: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


def _fk_numpy(q: np.ndarray) -> np.ndarray:
    """The same DH product in plain numpy."""
    T = np.eye(4)
    for th, d, a, al in zip(q, UR5.d_m, UR5.a_m, UR5.alpha_rad, strict=True):
        T = T @ _dh_numpy(th, d, a, al)
    return T


def _jacobian_numpy(q: np.ndarray) -> np.ndarray:
    """The geometric Jacobian (base frame, linear then angular rows) in plain numpy."""
    T = np.eye(4)
    origins, axes = [T[:3, 3].copy()], [T[:3, 2].copy()]
    for th, d, a, al in zip(q, UR5.d_m, UR5.a_m, UR5.alpha_rad, strict=True):
        T = T @ _dh_numpy(th, d, a, al)
        origins.append(T[:3, 3].copy())
        axes.append(T[:3, 2].copy())
    z, o = np.array(axes[:6]), np.array(origins[:6])
    return np.vstack([np.cross(z, origins[6] - o).T, z.T])


def main() -> None:
    """Print the table."""
    warm_up()
    rng = np.random.default_rng(0)
    qs = rng.uniform(-math.pi, math.pi, (256, 6))
    Ts = [UR5.fk(q) for q in qs]
    i = [0]

    def nxt() -> int:
        i[0] = (i[0] + 1) & 255
        return i[0]

    rows: list[tuple[str, float, float, str]] = []
    pm, pd = UR5.to_pinocchio()
    fid = pm.getFrameId("tool0")  # type: ignore[attr-defined]
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def fk_pin_bare() -> object:
        pin.forwardKinematics(pm, pd, qs[nxt()])
        return pin.updateFramePlacement(pm, pd, fid).homogeneous

    def jac_pin_bare() -> object:
        return pin.computeFrameJacobian(pm, pd, qs[nxt()], fid, lwa)

    for what, used, bare, nb, npy in (
            ("FK", lambda: UR5.fk(qs[nxt()]), fk_pin_bare, lambda: fk_numba(UR5, qs[nxt()]),
             lambda: _fk_numpy(qs[nxt()])),
            ("Jacobian", lambda: UR5.jacobian(qs[nxt()]), jac_pin_bare, lambda: jacobian_numba(UR5, qs[nxt()]),
             lambda: _jacobian_numpy(qs[nxt()]))):
        ref = _time_us(used, 5000)
        rows.append((f"{what}: URModel (pinocchio + Data pool, used)", *ref, "1.00×"))
        for label, fn, n in (("pinocchio bare (one Data, no pool)", bare, 5000), ("numba kernel", nb, 5000),
                             ("numpy", npy, 2000)):
            t = _time_us(fn, n)
            rows.append((f"{what}: {label}", *t, f"{t[0] / ref[0]:.2f}×"))
    ik = _time_us(lambda: UR5.ik(Ts[nxt()]), 5000)
    rows.append(("IK, all 8 branches", *ik, "target ≤ 50 µs"))
    rows.append(("IK nearest", *_time_us(lambda: UR5.ik_nearest(Ts[nxt()], Q0), 5000), ""))

    # planners: one control cycle each, the goal moving every 17 cycles (30 Hz at 500 Hz)
    T0 = UR5.fk(Q0)
    goals = []
    for k in range(64):
        T = T0.copy()
        T[:3, 3] += [0.1 * math.sin(k / 10), 0.05 * math.sin(k / 7), 0.05 * math.sin(k / 13)]
        goals.append(T)
    for kind in ("direct", "servo", "cartesian", "timeparam"):
        cfg = PlannerConfig(type=kind, goal_extrapolation_s=0.05, max_jerk_rad_s3=2000.0)  # type: ignore[arg-type]
        planner = make_planner(cfg, UR5, ROBOT, SAFETY)
        planner.reset(Q0, 0.0)
        step = [0]

        def cycle(planner: object = planner, step: list[int] = step) -> object:
            step[0] += 1
            t = step[0] * ROBOT.control_period_s
            if step[0] % 17 == 0:
                planner.set_goal(goals[(step[0] // 17) % 64], t)  # type: ignore[attr-defined]
            return planner.update(Q0, t)  # type: ignore[attr-defined]

        n = 2000 if kind != "timeparam" else 600
        med, p95 = _time_us(cycle, n, repeat=5)
        rows.append((f"planner {kind}: update per cycle (incl. set_goal every 17th)", med, p95,
                     "target ≤ 100 µs" if kind == "servo" else ""))
        planner.reset(Q0, 0.0)
        upd_only = _time_us(lambda planner=planner: planner.update(Q0, 0.01), 2000, repeat=5)  # type: ignore[misc]
        rows.append((f"planner {kind}: update only", *upd_only, ""))

    env = SafetyEnvelope(SAFETY, ROBOT, UR5)
    env.reset(Q0, 0.0)
    k_env = [0]
    q_goal = Q0 + 0.2

    def env_cycle() -> object:
        k_env[0] += 1
        t = k_env[0] * ROBOT.control_period_s
        return env.filter(q_goal if k_env[0] % 400 < 200 else Q0, t, t)

    rows.append(("safety envelope filter per cycle", *_time_us(env_cycle, 3000), ""))

    table = Table(title="kinematics & planning (µs per call)")
    for col in ("what", "median µs", "p95 µs", "ratio / target"):
        table.add_column(col)
    for name, med, p95, note in rows:
        table.add_row(name, f"{med:.2f}", f"{p95:.2f}", note)
    Console().print(table)


if __name__ == "__main__":
    main()
