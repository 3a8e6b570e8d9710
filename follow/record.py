"""`follow record`: camera → MCAP recording (+ the reference TCP trajectory when the camera knows the truth)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from follow.cameras import open_camera
from follow.errors import FollowError
from follow.evaluate import Trajectory
from follow.kinematics import model_by_name
from follow.mapping import reference_positions
from follow.profile import Profile
from follow.recording import TRUE_TIP_TOPIC, McapRecorder, check_writable, session_metadata
from follow.trajectories import write_csv

Progress = Callable[[int, int], None]


def reference_path_for(recording: str | Path) -> Path:
    """``recordings/xyz.mcap`` → ``recordings/xyz.ref.csv``."""
    p = Path(recording)
    return p.with_name(p.stem + ".ref.csv") if p.suffix == ".mcap" else p.with_name(p.name + ".ref.csv")


@dataclass
class RecordSummary:
    """What a recording session wrote."""

    output: Path
    frames: int = 0
    duration_s: float = 0.0
    wall_s: float = 0.0
    bytes_written: int = 0
    dropped_frames: int = 0
    reference: Path | None = None
    camera: str = ""
    stopped_by: str = "end of stream"
    extra: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"output": str(self.output), "frames": self.frames, "duration_s": self.duration_s,
                "wall_s": self.wall_s, "bytes": self.bytes_written, "bytes_per_frame":
                    (self.bytes_written / self.frames if self.frames else 0), "dropped_frames": self.dropped_frames,
                "reference": str(self.reference) if self.reference else None, "camera": self.camera,
                "stopped_by": self.stopped_by}


def record(profile: Profile, output: str | Path, *, force: bool = False, progress: Progress | None = None,
           total_hint: int = 0) -> RecordSummary:
    """Record the profile's camera to ``output`` (ROS 2 MCAP); for synthetic cameras also write the reference CSV.

    The reference is ``ref(t) = tcp_start + M · (tip(t) − tip(0))`` with tcp_start the FK of the profile's start
    joints and M the profile's mapping. Ctrl-C ends the recording cleanly: everything captured so far is kept.
    """
    out = Path(output)
    ref_path = reference_path_for(out)
    check_writable(out, force)
    camera = open_camera(profile.camera)
    summary = RecordSummary(output=out, camera=profile.camera.type)
    cam = profile.camera
    recorder = McapRecorder(out, force=force, metadata=session_metadata(
        "recording", profile.to_yaml(), {"camera": cam.type, "scenario": cam.scenario if cam.type == "synthetic" else ""}))
    stamps: list[float] = []
    tips: list[np.ndarray] = []
    wall0 = time.perf_counter()
    try:
        for frame in camera.frames():
            recorder.write_depth(frame, cam.depth_topic_name, cam.info_topic_name)
            if frame.true_tip_m is not None:
                recorder.write_point(TRUE_TIP_TOPIC, frame.stamp_s, frame.true_tip_m, frame.info.frame_id)
                stamps.append(frame.stamp_s)
                tips.append(np.asarray(frame.true_tip_m, dtype=np.float64))
            summary.frames += 1
            summary.duration_s = frame.stamp_s - (stamps[0] if stamps else 0.0)
            if progress is not None:
                progress(summary.frames, total_hint)
    except KeyboardInterrupt:
        summary.stopped_by = "interrupted (Ctrl-C)"
    finally:
        summary.dropped_frames = camera.dropped_frames
        camera.close()
        recorder.add_metadata("follow.summary", {"frames": str(summary.frames),
                                                 "dropped_frames": str(summary.dropped_frames)})
        recorder.close()
        summary.wall_s = time.perf_counter() - wall0
        summary.bytes_written = out.stat().st_size if out.exists() else 0
    if summary.frames == 0:
        raise FollowError(f"the {cam.type} camera produced no frames", "check the camera (or the scenario duration)")
    if tips:
        model = model_by_name(profile.robot.model)
        tcp0 = model.fk(np.deg2rad(np.asarray(profile.robot.q_start_deg)))[:3, 3]
        ref = reference_positions(np.array(tips), profile.mapping, tcp0)
        write_csv(ref_path, Trajectory(np.array(stamps), ref))
        summary.reference = ref_path
    return summary
