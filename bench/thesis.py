"""The thesis' comparison, reproduced: thesis-xyz replayed with each planner and with the thesis' own chains.

Records a synthetic thesis-xyz session, replays it on the simulated UR5 — the realistic arm, servoJ's 35 ms command →
motion delay (:mod:`follow.servoj`) — with `cartesian` (j = 1.7), `timeparam` and `servo` (all with the robust
perception), and with the thesis' chains (`vg_ror_sor` + cartesian, `vg_sor` + timeparam); prints per-axis accuracy,
RMSE, lag, peak joint acceleration and p99 jerk next to the thesis' numbers.

A second table replays `robust` on arms that lag 0 (the ideal arm), 35 and 70 ms over four scenes — smooth
(thesis-xyz, lissajous), min-jerk steps, and a teleporting target — with the arm's *measured* peak TCP speed (the
envelope caps it at 0.25 m/s) and the command → motion delay the run identified from the arm's feedback.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

from follow.evaluate import evaluate, joint_smoothness
from follow.formats.trajectories import RUN_TCP_TOPIC, load_joint_commands, load_trajectory, run_peak_tcp_speed_m_s
from follow.profile import load_profile
from follow.sessions.engine import replay
from follow.sessions.record import record

RUNS: dict[str, tuple[str, list[str]]] = {
    "robust perception + cartesian j=1.7": ("robust", ["planner.type=cartesian", "planner.jump_threshold=1.7"]),
    "robust perception + timeparam": ("robust", ["planner.type=timeparam"]),
    "robust (servo)": ("robust", []),
    "vg_ror_sor (thesis chain 1, cartesian)": ("vg_ror_sor", []),
    "vg_sor (thesis chain 2, timeparam)": ("vg_sor", []),
}
ARMS: dict[str, list[str]] = {
    "ideal arm (0 ms)": ["robot.sim_plant=ideal", "robot.sim_latency_s=0"],
    "servoJ arm, 35 ms (default)": [],
    "servoJ arm, 70 ms": ["robot.sim_latency_s=0.07"],
}
ARM_SCENES = ("thesis-xyz", "lissajous", "steps", "teleport")
THESIS = {"thesis: Cartesian path, VG+ROR+SOR": (85.79, 87.14, 79.63),
          "thesis: time parameterisation, VG+SOR": (97.32, 93.34, 91.77)}


def main() -> None:
    """Record, replay each configuration, print the comparison table."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "xyz.mcap"
        summary = record(load_profile("robust", ["camera.scenario=thesis-xyz"]), rec)
        assert summary.reference is not None
        reference = load_trajectory(summary.reference)
        table = Table(title="thesis-xyz on the simulated UR5 (synthetic Kinect v2)")
        for col in ("configuration", "X %", "Y %", "Z %", "3-D RMSE mm", "lag ms", "peak q̈ rad/s²", "p99 jerk rad/s³",
                    "perception mean ms"):
            table.add_column(col, justify="right")
        for name, (profile_name, overrides) in RUNS.items():
            run = Path(tmp) / f"{profile_name}-{len(overrides)}.run.mcap"
            s = replay(load_profile(profile_name, overrides), rec, run, force=True)
            ev = evaluate(reference, load_trajectory(run, RUN_TCP_TOPIC))
            cmds = load_joint_commands(run)
            sm = joint_smoothness(*cmds) if cmds is not None else None
            table.add_row(name, *(f"{a.accuracy_pct:.2f}" if a.accuracy_pct is not None else "n/a" for a in ev.axes),
                          f"{ev.rmse_3d_mm:.2f}", f"{ev.lag_s * 1e3:.1f}" if ev.lag_s is not None else "n/a",
                          f"{sm.peak_accel_rad_s2:.1f}" if sm else "", f"{sm.p99_jerk_rad_s3:.0f}" if sm else "",
                          f"{s.stage_stats['perception'].mean_ms:.1f}")
        for name, (x, y, z) in THESIS.items():
            table.add_row(name, f"{x:.2f}", f"{y:.2f}", f"{z:.2f}", "", "140 (total latency)", "", "", "550 (pre-proc.)")
        Console(width=200).print(table)
        arm_table(Path(tmp))


def arm_table(tmp: Path) -> None:
    """Print `robust` on the ideal, 35 ms and 70 ms arms over :data:`ARM_SCENES`."""
    table = Table(title="robust on arms that lag (accuracy = 100 − MAPE; the arm's measured TCP speed, cap 0.25 m/s)")
    for col in ("scene", "arm", "X %", "Y %", "Z %", "3-D RMSE mm", "lag ms", "measured peak TCP m/s",
                "identified delay ms"):
        table.add_column(col, justify="right")
    for scene in ARM_SCENES:
        rec = tmp / f"{scene}.mcap"
        summary = record(load_profile("robust", [f"camera.scenario={scene}"]), rec, force=True)
        assert summary.reference is not None
        reference = load_trajectory(summary.reference)
        for arm, overrides in ARMS.items():
            run = tmp / f"{scene}-arm.run.mcap"
            s = replay(load_profile("robust", overrides), rec, run, force=True)
            tcp = load_trajectory(run, RUN_TCP_TOPIC)
            ev = evaluate(reference, tcp)
            peak = run_peak_tcp_speed_m_s(run, tcp)
            table.add_row(scene, arm, *(f"{a.accuracy_pct:.2f}" if a.accuracy_pct is not None else "n/a" for a in ev.axes),
                          f"{ev.rmse_3d_mm:.2f}", f"{ev.lag_s * 1e3:.1f}" if ev.lag_s is not None else "n/a",
                          f"{peak:.3f}" if peak is not None else "n/a",
                          f"{s.arm_delay_ms:.1f}" if s.arm_delay_status.startswith("identified") and s.arm_delay_ms
                          is not None else s.arm_delay_status)
    for name, (x, y, z) in THESIS.items():
        table.add_row("thesis-xyz", name, f"{x:.2f}", f"{y:.2f}", f"{z:.2f}", "", "(0.14 s total latency)", "", "")
    Console(width=200).print(table)


if __name__ == "__main__":
    main()
