"""One unit of sweep work: replay one configuration on one recording (simulated time) and score it.

:func:`run_unit` is a module-level function over plain, picklable data, so a process pool and Dask workers import it
by reference: every worker must have this same ``follow`` importable.
"""

from __future__ import annotations

import copy
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from follow.evaluate import Evaluation

# metric columns of results.csv, in order; deterministic ones are identical digit for digit on every backend
FOLLOW_METRICS = ("accuracy_x_pct", "accuracy_y_pct", "accuracy_z_pct", "rmse_mm", "lag_ms",
                  "peak_tcp_speed_m_s", "arm_delay_ms", "frames", "targets")
# what a person sees (follow.evaluate): the arm at the reference's rest (mm/s, mm, s), the target's jumps and its
# frames without a hand; empty cells where the recording has no rest window / no target stream
PERSON_METRICS = ("still_path_mm_s", "still_p2p_mm", "still_std_mm", "still_rest_s", "target_jumps",
                  "target_jump_fraction", "target_frames_without_hand", "target_coverage")
DETERMINISTIC_METRICS = FOLLOW_METRICS + PERSON_METRICS
# measured wall-clock compute times of the replay (ms): they vary from run to run and machine to machine
TIMING_METRICS = ("perception_mean_ms", "perception_p99_ms", "total_mean_ms", "replay_wall_s")
METRICS = FOLLOW_METRICS + TIMING_METRICS + PERSON_METRICS  # the person's columns last: older columns keep their place


@dataclass(frozen=True)
class UnitTask:
    """What a worker needs for one unit (plain data only).

    Attributes:
        config: configuration index.
        recording_index: index of the recording in the spec.
        recording: path of the recording (as the worker sees it: a shared path on a cluster).
        reference: path of the reference CSV, or None to read ``ref_topic`` from the recording.
        ref_topic: PoseStamped topic of the reference inside the recording.
        profile: the resolved profile of the configuration (``Profile.to_dict()``), so workers need no profile files.
        run_path: where to keep the run MCAP; None: a temporary file, deleted after scoring.
    """

    config: int
    recording_index: int
    recording: str
    reference: str | None
    ref_topic: str | None
    profile: dict[str, Any]
    run_path: str | None = None

    @property
    def key(self) -> str:
        """The unit's identity in the journal: ``config:recording``."""
        return f"{self.config}:{self.recording_index}"


def run_unit(task: UnitTask) -> dict[str, float | int | None]:
    """Replay ``task``'s configuration on its recording and evaluate against the reference.

    Returns the metric columns (:data:`METRICS`): per-axis accuracy (%, 100 − MAPE), 3-D RMSE (mm), lag (ms), the
    arm's measured peak TCP speed (m/s), the identified command → motion delay (ms), frames and targets, the
    measured perception / total compute times (ms) and replay wall time (s); then what a person sees: the TCP path
    per second at rest (mm/s), the largest peak-to-peak and std of the axes at rest (mm), the rest time (s), the
    target jumps (count and fraction of the judged triples), the targets without a hand and the fraction of frames
    with a hand that got a target. Raises whatever the replay raises.
    """
    from follow.evaluate import evaluate
    from follow.formats.trajectories import RUN_TCP_TOPIC, load_targets, load_trajectory, run_peak_tcp_speed_m_s
    from follow.profile import profile_from_dict
    from follow.sessions.engine import replay

    profile = profile_from_dict(copy.deepcopy(task.profile))
    with tempfile.TemporaryDirectory(prefix="follow-sweep-") as tmp:
        run = Path(task.run_path) if task.run_path else Path(tmp) / "run.mcap"
        run.parent.mkdir(parents=True, exist_ok=True)
        summary = replay(profile, task.recording, run, force=True)
        reference = load_trajectory(task.reference) if task.reference else load_trajectory(task.recording, task.ref_topic)
        robot = load_trajectory(run, RUN_TCP_TOPIC)
        ev = evaluate(reference, robot, targets=load_targets(run))
        peak = run_peak_tcp_speed_m_s(run, robot)
    perception = summary.stage_stats.get("perception")
    total = summary.stage_stats.get("total")
    return {
        "accuracy_x_pct": ev.axis("x").accuracy_pct, "accuracy_y_pct": ev.axis("y").accuracy_pct,
        "accuracy_z_pct": ev.axis("z").accuracy_pct, "rmse_mm": ev.rmse_3d_mm,
        "lag_ms": ev.lag_s * 1000.0 if ev.lag_s is not None else None, "peak_tcp_speed_m_s": peak,
        "arm_delay_ms": summary.arm_delay_ms, "frames": summary.frames, "targets": summary.targets,
        "perception_mean_ms": perception.mean_ms if perception else None,
        "perception_p99_ms": perception.p99_ms if perception else None,
        "total_mean_ms": total.mean_ms if total else None, "replay_wall_s": summary.wall_s,
    } | person_metrics(ev)


def person_metrics(ev: Evaluation) -> dict[str, float | int | None]:
    """The :data:`PERSON_METRICS` columns of an evaluation (None where it has no rest window / no target stream)."""
    st, jumps, hand = ev.stillness, ev.target_jumps, ev.hand
    return {
        "still_path_mm_s": st.path_mm_s if st else None, "still_p2p_mm": st.p2p_max_mm if st else None,
        "still_std_mm": st.std_max_mm if st else None, "still_rest_s": st.rest_s if st else None,
        "target_jumps": jumps.count if jumps else None, "target_jump_fraction": jumps.fraction if jumps else None,
        "target_frames_without_hand": hand.target_frames_without_hand if hand else None,
        "target_coverage": hand.target_coverage if hand else None,
    }
