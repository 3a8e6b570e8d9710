"""`follow record`: camera → MCAP recording (+ the reference TCP trajectory when the camera knows the truth)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from follow.cameras import open_camera
from follow.errors import FollowError
from follow.evaluate import Trajectory
from follow.formats.color_images import BYTES_PER_COLOR_FRAME_ESTIMATE, write_color
from follow.formats.mcap_recorder import McapRecorder, session_metadata
from follow.formats.mcap_writer import chunk_compression_for
from follow.formats.preflight import check_free_space, check_writable
from follow.formats.topics import TRUE_TIP_TOPIC, compressed_depth_topic
from follow.formats.trajectories import write_csv
from follow.frames import DepthFrame
from follow.kinematics import model_by_name
from follow.mapping import reference_positions
from follow.profile import CameraConfig, Profile

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]

BYTES_PER_FRAME_ESTIMATE = 300_000  # a compressed 512×424 depth frame with its camera info, with margin
BYTES_PER_FRAME_ESTIMATE_RVL = 200_000  # the same, RVL-coded (≈121 KB measured), with margin
UNBOUNDED_ESTIMATE_S = 10.0  # free space demanded up front when the session length is unknown (live camera)


def bytes_per_frame_estimate(camera: CameraConfig) -> int:
    """On-disk bytes one recorded frame takes, with margin: depth in ``depth_format``, colour when recorded."""
    per_frame = BYTES_PER_FRAME_ESTIMATE_RVL if camera.depth_format == "rvl" else BYTES_PER_FRAME_ESTIMATE
    if camera.registered_color:
        per_frame += BYTES_PER_COLOR_FRAME_ESTIMATE[camera.color_format]
    return per_frame


def expected_frames(camera: CameraConfig) -> int | None:
    """Frames a session will hold when its length is known (synthetic scenario or ``duration_s``), else None."""
    if camera.type == "synthetic":
        from follow.cameras.synthetic import frame_count

        return frame_count(camera)
    if camera.duration_s is not None:
        return int(camera.duration_s * camera.fps_hz) + 1
    return None


class RealtimePacer:
    """Releases frames at their own clock: frame k waits until ``stamp_k − stamp_0`` s after the first one.

    A frame the consumer is more than ``late_s`` late for is refused (a live camera would have overwritten it), and
    counted in ``dropped``.
    """

    def __init__(self, late_s: float) -> None:
        self.late_s = late_s
        self.dropped = 0
        self._origin: tuple[float, float] | None = None

    def admit(self, stamp_s: float) -> bool:
        """Sleep until the frame stamped ``stamp_s`` is due; False (and counted) when it is already too late."""
        now = time.perf_counter()
        if self._origin is None:
            self._origin = (now, stamp_s)
            return True
        due = self._origin[0] + (stamp_s - self._origin[1])
        if now > due + self.late_s:
            self.dropped += 1
            return False
        if due > now:
            time.sleep(due - now)
        return True


class RecordHook(Protocol):
    """More data written into the recording beside the frames (e.g. the reference robot's TCP pose)."""

    def on_frame(self, recorder: McapRecorder, frame: DepthFrame) -> None: ...

    def finish(self, recorder: McapRecorder) -> None: ...  # before the file is finished; never raises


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
    reference_robot: str | None = None  # rtde://HOST whose TCP poses were logged as the reference
    reference_poses: int | None = None  # how many (None: no reference robot)

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"output": str(self.output), "frames": self.frames, "duration_s": self.duration_s,
                "wall_s": self.wall_s, "bytes": self.bytes_written, "bytes_per_frame":
                    (self.bytes_written / self.frames if self.frames else 0), "dropped_frames": self.dropped_frames,
                "reference": str(self.reference) if self.reference else None, "camera": self.camera,
                "stopped_by": self.stopped_by} | (
            {"reference_poses": self.reference_poses} if self.reference_poses is not None else {})


def record_session(profile: Profile, output: str | Path, *, reference_robot: str | None = None, force: bool = False,
                   progress: Progress | None = None) -> RecordSummary:
    """`follow record`: :func:`record`, with the TCP pose of ``reference_robot`` (``rtde://HOST``) logged into the
    recording as the reference when given (:mod:`follow.sessions.reference_robot`).

    That robot moves in real time, so the camera is then paced in real time too (``camera.realtime``), whatever the
    profile says: the poses and the frames must share one clock.
    """
    if reference_robot is None:
        return record(profile, output, force=force, progress=progress)
    import dataclasses

    from follow.sessions.reference_robot import open_reference_robot

    profile = profile.replace(camera=dataclasses.replace(profile.camera, realtime=True))
    with open_reference_robot(reference_robot, profile.robot) as ref:
        summary = record(profile, output, force=force, progress=progress, hook=ref)
    summary.reference_robot, summary.reference_poses = reference_robot, ref.written
    return summary


def record(profile: Profile, output: str | Path, *, force: bool = False, progress: Progress | None = None,
           total_hint: int = 0, hook: RecordHook | None = None) -> RecordSummary:
    """Record the profile's camera to ``output`` (ROS 2 MCAP); for synthetic cameras also write the reference CSV.

    The reference is ``ref(t) = tcp_start + M · (tip(t) − tip(0))`` with tcp_start the FK of the profile's start
    joints and M the profile's mapping. Ctrl-C ends the recording cleanly: everything captured so far is kept.
    An unwritable ``output`` or too little free disk space fails before the camera opens; a disk that fills up
    during capture raises a :class:`RecordingError` and leaves a file readable up to its last complete chunk.
    With ``camera.realtime`` frames are paced at their own clock and late ones are dropped; dropped frames (the
    device's and the pacer's) are in the summary and in the ``follow.summary`` metadata.
    ``camera.depth_format`` "raw" stores ``sensor_msgs/Image`` on ``camera.depth_topic_name``; "rvl" stores the
    lossless ``"16UC1; compressedDepth rvl"`` CompressedImage on ``<depth_topic_name>/compressedDepth``; the
    ``follow`` metadata says which (``depth_format``, ``depth_topic``, ``chunk_compression``).
    """
    out = Path(output)
    ref_path = reference_path_for(out)
    cam = profile.camera
    check_writable(out, force)
    n_expected = expected_frames(cam)
    n_space = n_expected if n_expected is not None else int(UNBOUNDED_ESTIMATE_S * cam.fps_hz)
    check_free_space(out, n_space * bytes_per_frame_estimate(cam))
    compression, level = chunk_compression_for(cam.depth_format)
    depth_topic = compressed_depth_topic(cam.depth_topic_name) if cam.depth_format == "rvl" else cam.depth_topic_name
    camera = open_camera(cam)
    summary = RecordSummary(output=out, camera=cam.type)
    try:
        recorder = McapRecorder(out, force=force, compression=compression, compression_level=level,
                                metadata=session_metadata("recording", profile.to_yaml(), {
                                    "camera": cam.type, "scenario": cam.scenario if cam.type == "synthetic" else "",
                                    "depth_format": cam.depth_format, "depth_topic": depth_topic,
                                    "chunk_compression": f"{compression} {level}" if compression == "zstd" else "none"}))
    except BaseException:
        camera.close()
        raise
    pacer = RealtimePacer(1.0 / cam.fps_hz) if cam.realtime else None
    stamps: list[float] = []
    tips: list[np.ndarray] = []
    first_stamp_s: float | None = None
    wall0 = time.perf_counter()
    try:
        for frame in camera.frames():
            if pacer is not None and not pacer.admit(frame.stamp_s):
                continue
            recorder.write_depth(frame, cam.depth_topic_name, cam.info_topic_name, cam.depth_format)
            color = getattr(camera, "registered_bgrx", None) if cam.registered_color else None
            if color is not None:
                write_color(recorder, cam.depth_topic_name, color, frame.stamp_s, frame.info.frame_id,
                            cam.color_format, cam.color_jpeg_quality)
            if frame.true_tip_m is not None:
                recorder.write_point(TRUE_TIP_TOPIC, frame.stamp_s, frame.true_tip_m, frame.info.frame_id)
                stamps.append(frame.stamp_s)
                tips.append(np.asarray(frame.true_tip_m, dtype=np.float64))
            elif cam.type == "synthetic":
                # A synthetic frame without a tip has no hand in view: a NaN row in the reference.
                stamps.append(frame.stamp_s)
                tips.append(np.full(3, np.nan))
            if hook is not None:
                hook.on_frame(recorder, frame)
            if first_stamp_s is None:
                first_stamp_s = frame.stamp_s
            summary.frames += 1
            summary.duration_s = frame.stamp_s - first_stamp_s
            if progress is not None:
                progress(summary.frames, total_hint or n_expected or 0)
    except KeyboardInterrupt:
        summary.stopped_by = "interrupted (Ctrl-C)"
    finally:
        summary.dropped_frames = camera.dropped_frames + (pacer.dropped if pacer else 0)
        camera.close()
        if hook is not None:
            hook.finish(recorder)
        recorder.add_metadata("follow.summary", {
            "frames": str(summary.frames), "dropped_frames": str(summary.dropped_frames),
            "duration_s": f"{summary.duration_s:.6f}", "stopped_by": summary.stopped_by})
        recorder.close()
        summary.wall_s = time.perf_counter() - wall0
        summary.bytes_written = out.stat().st_size if out.exists() else 0
    if summary.dropped_frames:
        log.warning("%s: %d camera frames were dropped (recorded %d)", out, summary.dropped_frames, summary.frames)
    if summary.frames == 0:
        raise FollowError(f"the {cam.type} camera produced no frames", "check the camera (or the scenario duration)")
    if tips:
        # frames without a tip (no hand in view) are "nan" rows; a relative mapping starts from the first tip in view
        tip_m, stamp_s = np.array(tips), np.array(stamps)
        seen = np.all(np.isfinite(tip_m), axis=1)
        model = model_by_name(profile.robot.model)
        tcp0 = model.fk(np.deg2rad(np.asarray(profile.robot.q_start_deg)))[:3, 3]
        ref = reference_positions(tip_m[seen], profile.mapping, tcp0) if seen.any() else np.zeros((0, 3))
        write_csv(ref_path, Trajectory(stamp_s[seen], ref, no_hand_t_s=stamp_s[~seen]))
        summary.reference = ref_path
    return summary
