"""The run MCAP: what the engine did, on the contract's topics, stamped in the recording's clock."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from follow.formats import rosmsg
from follow.formats.mcap_recorder import McapRecorder, session_metadata
from follow.formats.mcap_writer import chunk_compression_for
from follow.frames import DepthFrame, FloatArray, depth_to_points
from follow.perception.tracking import TrackDecision

if TYPE_CHECKING:
    from follow.formats.scene import SceneWriter
    from follow.mapping import GoalUpdate
    from follow.perception import Detection
    from follow.profile import Profile

TARGET_TOPIC = "/follow/target"
RAW_NEAREST_TOPIC = "/follow/raw_nearest"
GOAL_TOPIC = "/follow/tcp_goal"
TCP_TOPIC = "/follow/tcp_pose"
JOINTS_TOPIC = "/follow/joint_states"
COMMAND_TOPIC = "/follow/joint_command"
TIMING_TOPIC = "/follow/timing"
SAFETY_TOPIC = "/follow/safety"
CANDIDATES_TOPIC = "/follow/candidates"
TRACKING_TOPIC = "/follow/tracking"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
BASE_FRAME = "base"


class RunLog:
    """Writes a run: targets (camera frame), goals and TCP poses (base frame), joints, timings, safety events."""

    def __init__(self, path: str | Path, profile: Profile, *, force: bool, camera_frame: str,
                 source: str = "", depth_format: str | None = None) -> None:
        """``profile``: the run's resolved profile (stored as metadata; ``run.scene*`` say whether and how the 3-D
        scene is written). ``depth_format``: the run also carries the camera's depth frames in this format ("raw" |
        "rvl", see :meth:`depth`), its chunks compressed as a recording of that format; None: run topics only."""
        extra = {"source": source}
        compression, level = chunk_compression_for(depth_format or "raw")
        if depth_format is not None:
            extra["depth_format"] = depth_format
        self.recorder = McapRecorder(path, force=force, metadata=session_metadata("run", profile.to_yaml(), extra),
                                     compression=compression, compression_level=level)
        self.camera_frame = camera_frame
        self.depth_format = depth_format
        self.depth_frames = 0
        self.scene: SceneWriter | None = None
        self._cloud_rate_hz = profile.run.scene_cloud_rate_hz
        if profile.run.scene:
            from follow.formats.scene import SceneWriter

            self.scene = SceneWriter(self.recorder, profile, camera_frame=camera_frame,
                                     joint_rate_hz=profile.run.scene_tf_rate_hz,
                                     cloud_rate_hz=profile.run.scene_cloud_rate_hz,
                                     cloud_stride=profile.run.scene_cloud_stride,
                                     robot_meshes=profile.run.scene_meshes)
            self.scene.warm_up()

    def depth(self, frame: DepthFrame, depth_topic: str, info_topic: str) -> None:
        """A camera frame as a recording stores it (so the run replays like one); needs ``depth_format``."""
        if self.depth_format is None:
            raise ValueError("this run was opened without a depth format")
        self.recorder.write_depth(frame, depth_topic, info_topic, self.depth_format)
        self.depth_frames += 1

    @property
    def path(self) -> Path:
        """The run file."""
        return self.recorder.path

    def target(self, stamp_s: float, p_cam_m: FloatArray) -> None:
        """The chosen target (camera frame, m), and its sphere in the scene."""
        self.recorder.write_point(TARGET_TOPIC, stamp_s, p_cam_m, self.camera_frame)
        if self.scene is not None:
            self.scene.target(stamp_s, p_cam_m)

    def raw_nearest(self, stamp_s: float, p_cam_m: FloatArray) -> None:
        """The plain nearest point of the frame (camera frame, m), for diagnostics."""
        self.recorder.write_point(RAW_NEAREST_TOPIC, stamp_s, p_cam_m, self.camera_frame)

    def goal(self, stamp_s: float, T_base_goal: FloatArray) -> None:
        """A published TCP goal (base frame), and its sphere in the scene."""
        self.recorder.write_pose(GOAL_TOPIC, stamp_s, T_base_goal, BASE_FRAME)
        if self.scene is not None:
            self.scene.goal(stamp_s, T_base_goal)

    def cycle(self, stamp_s: float, T_base_tool: FloatArray, q_rad: FloatArray, qd_rad_s: FloatArray,
              q_command_rad: FloatArray) -> None:
        """One control cycle: the actual TCP and joints and the command that was sent (and the arm's /tf, at the
        scene's rate, stamped like the joint state)."""
        self.recorder.write_pose(TCP_TOPIC, stamp_s, T_base_tool, BASE_FRAME)
        self.recorder.write_joints(JOINTS_TOPIC, stamp_s, q_rad, qd_rad_s)
        self.recorder.write_joints(COMMAND_TOPIC, stamp_s, q_command_rad)
        if self.scene is not None:
            self.scene.joint_state(stamp_s, q_rad)

    def cycles(self, stamps_s: FloatArray, tcp_xyz_m: FloatArray, tcp_quat_xyzw: FloatArray, q_rad: FloatArray,
               qd_rad_s: FloatArray, q_command_rad: FloatArray) -> None:
        """n control cycles at once (a live run's loop log): stamps (n,) s, the TCP positions (n, 3) m and unit
        quaternions (n, 4) x, y, z, w (w ≥ 0 as :func:`follow.geometry.matrix_to_quat` gives them), the joints,
        joint velocities and commands (n, 6) rad, rad/s, rad. The same messages as n :meth:`cycle` calls
        (``tests/unit/test_runlog_batch.py``), written in one step per topic."""
        stamps = np.asarray(stamps_s, dtype=np.float64).reshape(-1)
        if stamps.size == 0:
            return
        self.recorder.write_cdr_rows(TCP_TOPIC, rosmsg.POSE_STAMPED,
                                     rosmsg.pose_cdr_rows(stamps, tcp_xyz_m, tcp_quat_xyzw, BASE_FRAME), stamps)
        self.recorder.write_cdr_rows(JOINTS_TOPIC, rosmsg.JOINT_STATE,
                                     rosmsg.joint_state_cdr_rows(stamps, q_rad, qd_rad_s), stamps)
        self.recorder.write_cdr_rows(COMMAND_TOPIC, rosmsg.JOINT_STATE,
                                     rosmsg.joint_state_cdr_rows(stamps, q_command_rad), stamps)
        if self.scene is not None:
            q = np.asarray(q_rad, dtype=np.float64).reshape(-1, 6)
            for stamp_s, q_i in zip(stamps.tolist(), q, strict=True):
                self.scene.joint_state(stamp_s, q_i)

    def frame(self, stamp_s: float, detection: Detection, goal: GoalUpdate, stage_ms: dict[str, float],
              arm_delay_s: float | None = None, depth: DepthFrame | None = None) -> None:
        """Everything one processed frame produced, stamped ``stamp_s`` (the frame's stamp, s) — the one way a replay
        and a live session log a frame: the target, the raw nearest point, the candidates and the tracker's decision
        (those perception gave), the TCP goal when the mapping published one, and the frame's :meth:`timing`
        (``stage_ms`` in ms, the detection's point counts, ``arm_delay_s`` in s or None); with ``depth`` (the frame)
        the scene's point cloud when one is due."""
        if detection.point_m is not None:
            self.target(stamp_s, detection.point_m)
        elif self.scene is not None:
            self.scene.target(stamp_s, None)
        if depth is not None and self.scene is not None and self._cloud_rate_hz > 0 and self.scene.cloud_due(stamp_s):
            self.scene.cloud(stamp_s, depth_to_points(depth.depth_m(), depth.info))
        if detection.raw_nearest_m is not None:
            self.raw_nearest(stamp_s, detection.raw_nearest_m)
        if detection.candidates_m is not None:
            self.candidates(stamp_s, detection.candidates_m)
        if detection.tracking is not None:
            self.tracking(stamp_s, detection.tracking)
        if goal.published and goal.T_base_goal is not None:
            self.goal(stamp_s, goal.T_base_goal)
        self.timing(stamp_s, stage_ms, detection.stage_points, arm_delay_s=arm_delay_s)

    def timing(self, stamp_s: float, stage_ms: dict[str, float], points: dict[str, int],
               arm_delay_s: float | None = None) -> None:
        """Per-frame stage timings (ms) and point counts; ``arm_delay_s``: the arm's command → motion delay the
        frame's target was predicted over (s), logged as ``arm_delay_ms``."""
        values = {f"{k}_ms": f"{v:.4f}" for k, v in stage_ms.items()}
        values.update({f"{k}_points": str(v) for k, v in points.items()})
        if arm_delay_s is not None:
            values["arm_delay_ms"] = f"{arm_delay_s * 1e3:.3f}"
        self.recorder.write_diagnostic(TIMING_TOPIC, stamp_s, "timing", "", values)

    def candidates(self, stamp_s: float, points_cam_m: FloatArray) -> None:
        """The frame's fingertip candidates (camera frame, m; nearest first) as a geometry_msgs/PoseArray on
        ``/follow/candidates`` (identity orientations), for Foxglove / rviz2."""
        t = rosmsg.typestore().types
        pts = np.asarray(points_cam_m, dtype=np.float64).reshape(-1, 3)
        quat = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        poses = [t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]),
                                                                                   z=float(p[2])), orientation=quat)
                 for p in pts]
        ns = round(stamp_s * 1e9)
        header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                                                nanosec=ns % 1_000_000_000),
                                          frame_id=self.camera_frame)
        self.recorder.write(CANDIDATES_TOPIC, POSE_ARRAY, t[POSE_ARRAY](header=header, poses=poses), stamp_s)

    def tracking(self, stamp_s: float, decision: TrackDecision) -> None:
        """The fingertip tracker's decision as a DiagnosticStatus on ``/follow/tracking``: message = ``action: reason`` (why
        this frame has the target it has, or none); values ``action`` (none, acquiring, acquire, keep, hold, switch,
        coast, lost), ``target`` (true / false), ``chosen`` (index into ``/follow/candidates``), ``candidates``,
        ``lead_mm`` (how much nearer the nearest candidate is, mm), ``challenger_frames``, ``match_mm`` (the followed
        tip's distance from its prediction, mm), ``held_s`` (how long it has been matched in every frame, s); level
        WARN on a switch or a loss."""
        d = decision
        values = {"action": d.action, "target": str(d.has_target).lower(), "chosen": str(d.chosen),
                  "candidates": str(d.candidates), "lead_mm": f"{d.lead_m * 1e3:.2f}",
                  "challenger_frames": str(d.challenger_frames), "match_mm": f"{d.match_m * 1e3:.2f}",
                  "held_s": f"{d.held_s:.3f}"}
        level = 1 if d.action in ("switch", "lost") else 0
        self.recorder.write_diagnostic(TRACKING_TOPIC, stamp_s, "tracking", f"{d.action}: {d.reason}", values, level)

    def safety(self, stamp_s: float, kind: str, detail: str, level: int = 1) -> None:
        """A safety event: what the envelope clamped or refused."""
        self.recorder.write_diagnostic(SAFETY_TOPIC, stamp_s, kind, detail, {"kind": kind}, level)

    def close(self, summary: dict[str, str] | None = None) -> None:
        """Write the end-of-run summary as metadata and finish the file."""
        if summary:
            self.recorder.add_metadata("follow.summary", summary)
        self.recorder.close()
