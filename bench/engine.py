"""Engine benchmark: per-frame latency from frame in to first setpoint out, per shipped profile.

Frames come from the synthetic Kinect v2 camera (thesis-xyz), the robot is the simulator; the numbers are the
compute time of perception + mapping + planner + the first control cycle, on one core. Ratios are against the
thesis chain (vg_sor) measured in the same run, and against the thesis' reported 0.14 s total latency.
"""

from __future__ import annotations

import time

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.cameras.synthetic import render_frame
from follow.profile import CameraConfig, load_profile
from follow.robots.sim import SimRobot
from follow.sessions.engine import EngineCore

PROFILES = ("raw", "vg", "vg_sor", "vg_ror_sor", "robust")
THESIS_TOTAL_LATENCY_MS = 140.0


def measure(profile_name: str, n_frames: int = 60) -> dict[str, float]:
    """Median / p99 latency (ms) and the fingertip error (mm) of one profile over ``n_frames`` synthetic frames."""
    profile = load_profile(profile_name)
    cam = CameraConfig(scenario="thesis-xyz")
    frames = [render_frame(cam, t) for t in np.linspace(0.0, 20.0, n_frames)]
    robot = SimRobot(profile.robot)
    core = EngineCore(profile, frames[0].info, robot.state().q_rad, 0.0)
    core.warm_up(frames[0])
    robot.reset(robot.state().q_rad, frames[0].stamp_s)
    latencies, errors = [], []
    for frame in frames:
        t0 = time.perf_counter()
        result = core.on_frame(frame)
        cycle = core.on_cycle(robot.state())
        latencies.append((time.perf_counter() - t0) * 1e3)
        robot.command(cycle.q_command_rad)
        robot.wait_cycle()
        if result.detection.point_m is not None and frame.true_tip_m is not None:
            errors.append(float(np.linalg.norm(result.detection.point_m - frame.true_tip_m)) * 1e3)
    lat = np.array(latencies)
    err = np.array(errors) if errors else np.array([np.nan])
    return {"median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99)),
            "err_median_mm": float(np.median(err)), "err_p95_mm": float(np.percentile(err, 95)),
            "found": len(errors) / len(frames)}


def main() -> None:
    """Print the per-profile latency table with ratios."""
    results = {name: measure(name) for name in PROFILES}
    base = results["vg_sor"]["median_ms"]
    table = Table(title="Engine: frame in → first setpoint out (synthetic Kinect v2 frames, one core)")
    for col in ("profile", "median ms", "p99 ms", "× faster than vg_sor", "× faster than thesis 140 ms",
                "tip error median mm", "p95 mm", "found"):
        table.add_column(col, justify="right")
    for name, r in results.items():
        table.add_row(name, f"{r['median_ms']:.2f}", f"{r['p99_ms']:.2f}", f"{base / r['median_ms']:.1f}",
                      f"{THESIS_TOTAL_LATENCY_MS / r['median_ms']:.0f}", f"{r['err_median_mm']:.1f}",
                      f"{r['err_p95_mm']:.1f}", f"{r['found']:.0%}")
    Console(width=160).print(table)


if __name__ == "__main__":
    main()
