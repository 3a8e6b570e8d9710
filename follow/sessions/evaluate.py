"""`follow evaluate`: a run scored against its reference, with what the run says about its arm (the library behind
the command: load both trajectories and the run's targets → :func:`follow.evaluate.evaluate` (accuracy, stillness
at rest, target jumps, targets without a hand) → the arm's delay, peak TCP speed and joint smoothness → the
plot)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from follow.errors import ConfigError
from follow.evaluate import (
    ASSOCIATIONS,
    DEFAULT_MAX_DIFF_S,
    JUMP_THRESHOLD_M,
    Evaluation,
    JointSmoothness,
    evaluate,
    joint_smoothness,
)
from follow.formats.trajectories import (
    RUN_TCP_TOPIC,
    load_arm_delay_ms,
    load_joint_commands,
    load_targets,
    load_trajectory,
    run_peak_tcp_speed_m_s,
)


@dataclass
class RunEvaluation:
    """What `follow evaluate` found.

    Attributes:
        evaluation: accuracy per axis, errors and lag; stillness at rest, target jumps and targets without a hand
            (:class:`follow.evaluate.Evaluation`).
        arm_delay_ms: the command → motion delay the run identified and predicted over (ms; None: not a run MCAP).
        peak_tcp_speed_m_s: the arm's measured peak TCP speed (m/s), None when the run does not say.
        joints: smoothness of the joint commands (None when the run holds none).
        plot: the plot written, None when none was asked for.
    """

    evaluation: Evaluation
    arm_delay_ms: float | None = None
    peak_tcp_speed_m_s: float | None = None
    joints: JointSmoothness | None = None
    plot: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``: the evaluation's, then the arm's, the plot and the joints."""
        return (self.evaluation.to_dict() | {"arm_delay_ms": self.arm_delay_ms,
                                             "peak_tcp_speed_m_s": self.peak_tcp_speed_m_s}
                | ({"plot": str(self.plot)} if self.plot else {})
                | ({"joints": self.joints.to_dict()} if self.joints else {}))


def evaluate_run(reference: str | Path, run: str | Path, *, ref_topic: str | None = None, run_topic: str | None = None,
                 max_lag_s: float = 1.0, association: str = "interpolate", max_diff_s: float = DEFAULT_MAX_DIFF_S,
                 plot: str | Path | None = None, jump_threshold_m: float = JUMP_THRESHOLD_M) -> RunEvaluation:
    """Score ``run`` against ``reference`` and say what the run tells of its arm; write the per-axis plot to ``plot``.

    Args:
        reference: CSV ``t,x,y,z``, TUM text, or an MCAP / ROS bag with a PoseStamped reference (``ref_topic``).
        run: a run MCAP (its :data:`~follow.formats.trajectories.RUN_TCP_TOPIC`, or ``run_topic``), a CSV / TUM
            trajectory or a bag.
        max_lag_s: the largest lag searched (s).
        association: ``interpolate`` (the run at every reference time) or ``nearest`` (evo's nearest-time pairs
            within ``max_diff_s`` s).
        plot: an image path for reference vs robot per axis (None: no plot).
        jump_threshold_m: a second difference of the run's targets above this is a jump (m).

    Raises:
        ConfigError: an unknown ``association`` or a ``max_diff_s`` that is not positive.
        RecordingError: a trajectory cannot be read, or the two do not overlap.
    """
    ref = load_trajectory(reference, ref_topic)
    robot = load_trajectory(run, run_topic or RUN_TCP_TOPIC)
    if association not in ASSOCIATIONS:
        raise ConfigError(f"--associate {association!r} is unknown", f"use one of {', '.join(ASSOCIATIONS)}")
    if not max_diff_s > 0:
        raise ConfigError(f"--max-diff {max_diff_s} must be positive", "give the largest time gap in seconds, e.g. 0.01")
    if not jump_threshold_m > 0:
        raise ConfigError(f"--jump-threshold {jump_threshold_m * 1000:g} mm must be positive",
                          "give the second difference that counts as a jump in millimetres, e.g. 50")
    ev = evaluate(ref, robot, max_lag_s=max_lag_s, association=association, max_diff_s=max_diff_s,
                  targets=load_targets(run), jump_threshold_m=jump_threshold_m)
    commands = load_joint_commands(run)
    out = RunEvaluation(ev, arm_delay_ms=load_arm_delay_ms(run), peak_tcp_speed_m_s=run_peak_tcp_speed_m_s(run, robot),
                        joints=joint_smoothness(*commands) if commands is not None else None)
    if plot is not None:
        from follow.sessions.plots import plot_axes

        out.plot = plot_axes(ref, robot, ev, plot, title=Path(run).name)
    return out
