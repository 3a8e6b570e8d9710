"""The embedded default job: a synthetic thesis-xyz session recorded, replayed on the simulated UR5, evaluated.

The simulated UR5 is the realistic one (servoJ's 35 ms command → motion delay, :mod:`follow.servoj`); ``robust`` is
also replayed on the ideal arm (no delay) beside it, so the cost of the delay is in the same table."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from follow.evaluate import Evaluation, evaluate
from follow.formats.trajectories import RUN_TCP_TOPIC, load_targets, load_trajectory, run_peak_tcp_speed_m_s
from follow.profile import load_profile
from follow.sessions.engine import SessionSummary, replay
from follow.sessions.plots import plot_axes
from follow.sessions.record import RecordSummary, record

IDEAL_ARM = ["robot.sim_plant=ideal", "robot.sim_latency_s=0"]
# run name → (profile, overrides)
DEMO_RUNS: dict[str, tuple[str, list[str]]] = {
    "vg_sor": ("vg_sor", []),
    "robust": ("robust", []),
    "robust_ideal_arm": ("robust", IDEAL_ARM),
}


@dataclass
class DemoResult:
    """Paths and scores of the demo (each evaluation with its stillness at rest, target jumps and targets without a
    hand)."""

    recording: RecordSummary
    runs: dict[str, SessionSummary] = field(default_factory=dict)
    evaluations: dict[str, Evaluation] = field(default_factory=dict)
    plots: dict[str, Path] = field(default_factory=dict)
    peak_tcp_speed_m_s: dict[str, float | None] = field(default_factory=dict)


def run_demo(out_dir: str | Path, runs: dict[str, tuple[str, list[str]]] | None = None, scenario: str = "thesis-xyz",
             progress: Callable[[str], Callable[[int, int], None]] | None = None,
             recordings_dir: str | Path | None = None) -> DemoResult:
    """Record ``scenario`` synthetically, replay it through each run's profile (``runs``: name → (profile,
    overrides), default :data:`DEMO_RUNS`), evaluate and plot. The recording and its ``.ref.csv`` go to
    ``recordings_dir`` (default: ``out_dir``), the runs and plots to ``out_dir``."""
    runs = DEMO_RUNS if runs is None else runs
    out = Path(out_dir)
    rec_path = Path(recordings_dir if recordings_dir is not None else out) / f"{scenario}.mcap"
    first_profile = next(iter(runs.values()))[0]
    base = load_profile(first_profile, [f"camera.scenario={scenario}"])
    rec = record(base, rec_path, force=True, progress=progress("record") if progress else None)
    assert rec.reference is not None
    reference = load_trajectory(rec.reference)
    result = DemoResult(recording=rec)
    for name, (profile_name, overrides) in runs.items():
        profile = load_profile(profile_name, overrides)
        run_path = out / f"{scenario}.{name}.run.mcap"
        result.runs[name] = replay(profile, rec_path, run_path, force=True,
                                   progress=progress(f"replay {name}") if progress else None)
        robot = load_trajectory(run_path, RUN_TCP_TOPIC)
        ev = evaluate(reference, robot, targets=load_targets(run_path))
        result.evaluations[name] = ev
        result.peak_tcp_speed_m_s[name] = run_peak_tcp_speed_m_s(run_path, robot)
        result.plots[name] = plot_axes(reference, robot, ev, out / f"{scenario}.{name}.png", title=f"{scenario}, {name}")
    return result
