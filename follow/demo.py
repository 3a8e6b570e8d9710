"""The embedded default job: a synthetic thesis-xyz session recorded, replayed on the simulated UR5, evaluated."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from follow.engine import SessionSummary, replay
from follow.evaluate import Evaluation, evaluate
from follow.plots import plot_axes
from follow.profile import load_profile
from follow.record import RecordSummary, record
from follow.trajectories import RUN_TCP_TOPIC, load_trajectory

DEMO_PROFILES = ("vg_sor", "robust")


@dataclass
class DemoResult:
    """Paths and scores of the demo."""

    recording: RecordSummary
    runs: dict[str, SessionSummary] = field(default_factory=dict)
    evaluations: dict[str, Evaluation] = field(default_factory=dict)
    plots: dict[str, Path] = field(default_factory=dict)


def run_demo(out_dir: str | Path, profiles: tuple[str, ...] = DEMO_PROFILES, scenario: str = "thesis-xyz",
             progress: Callable[[str], Callable[[int, int], None]] | None = None) -> DemoResult:
    """Record ``scenario`` synthetically, replay it through each profile, evaluate and plot (files in ``out_dir``)."""
    out = Path(out_dir)
    rec_path = out / f"{scenario}.mcap"
    base = load_profile(profiles[0], [f"camera.scenario={scenario}"])
    rec = record(base, rec_path, force=True, progress=progress("record") if progress else None)
    assert rec.reference is not None
    reference = load_trajectory(rec.reference)
    result = DemoResult(recording=rec)
    for name in profiles:
        profile = load_profile(name)
        run_path = out / f"{scenario}.{name}.run.mcap"
        result.runs[name] = replay(profile, rec_path, run_path, force=True,
                                   progress=progress(f"replay {name}") if progress else None)
        robot = load_trajectory(run_path, RUN_TCP_TOPIC)
        ev = evaluate(reference, robot)
        result.evaluations[name] = ev
        result.plots[name] = plot_axes(reference, robot, ev, out / f"{scenario}.{name}.png", title=f"{scenario}, {name}")
    return result
