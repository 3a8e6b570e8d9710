"""``follow export``: a run (or any MCAP with the arm's joint states) with its 3-D scene added, for Foxglove, Rerun
and rviz2.

Every message of the input is copied as it is (schemas, channels with their metadata, log and publish times,
metadata records, attachments); the scene of :mod:`follow.formats.scene` is computed from the input's joint states
(``sensor_msgs/JointState`` with UR's joint names, optionally tf-prefixed), targets (``/follow/target``) and goals
(``/follow/tcp_goal``), with the profile stored in the input's ``follow.profile`` metadata (UR5 and the default
mapping when there is none). Input topics that carry a scene topic's name (``/tf``, ``/tf_static``,
``/robot_description``, …) are replaced, not copied: an exported run exports again to the same file.

The point cloud comes from depth frames: the input's own (a run written with a depth format) or those of
``depth_recording`` (the recording the run was replayed from: same clock).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from follow import __version__
from follow.errors import ConfigError, FollowError, RecordingError
from follow.formats import rosmsg, scene
from follow.formats.mcap_reader import open_recording
from follow.formats.preflight import check_writable, os_error_text
from follow.formats.runlog import GOAL_TOPIC, JOINTS_TOPIC, TARGET_TOPIC
from follow.formats.topics import base_image_topic
from follow.frames import DepthFrame, FloatArray, depth_to_points
from follow.kinematics import URModel, model_by_name
from follow.profile import Profile, profile_from_dict

log = logging.getLogger(__name__)

JOINT_TOPIC_PREFERENCE = (JOINTS_TOPIC, "/joint_states")


# ---------------------------------------------------------------- raw records
def _records(path: Path) -> Iterator[Schema | Channel | Message | Metadata | Attachment]:
    """Every schema, channel, message, metadata and attachment record in file order; a truncated or damaged file
    ends at its last readable record (with a warning)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed in finally
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {os_error_text(exc)}", "check the path and permissions") from None
    try:
        records = iter(StreamReader(f, validate_crcs=True, record_size_limit=1 << 30).records)
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception as exc:
                log.warning("%s: stopped reading at a damaged or incomplete record (%s)", path,
                            str(exc) or "the file ends inside a record")
                return
            if isinstance(record, (Schema, Channel, Message, Metadata, Attachment)):
                yield record
    finally:
        f.close()


def _check_mcap(path: Path) -> None:
    if not path.is_file():
        raise RecordingError(f"{path} does not exist" if not path.exists() else f"{path} is not a file",
                             "give the path of a run or recording (.mcap)")
    with open(path, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise RecordingError(f"{path} is not an MCAP file (bad magic bytes)",
                                 "give an .mcap run or recording, or convert a bag with `follow import`")


# ---------------------------------------------------------------- what the scene is computed from
@dataclass
class SceneInputs:
    """What a run's scene is computed from (:func:`scene_inputs`).

    Attributes:
        path: the run (or foreign MCAP).
        joint_topic: the JointState topic used; ``joint_order``: for each of UR's joints (UR order), its index in
            that topic's ``name`` / ``position`` arrays.
        profile, model: the run's profile (stored, given, or the defaults) and arm.
        profile_source: "given", "metadata" or "default".
        camera_frame: the frame targets and clouds are in (the targets' frame id, else the camera info's).
        topics: every topic of the input → its schema name.
        start_ns: the earliest log time or joint-state stamp of the input (``/tf_static`` is stamped there), ns.
        q_start_rad: the first joint state (6,) rad; ``first_target_cam_m``: the first finite target (3,), or None.
    """

    path: Path
    joint_topic: str
    joint_order: tuple[int, ...]
    profile: Profile
    model: URModel
    profile_source: str
    camera_frame: str
    topics: dict[str, str]
    start_ns: int
    q_start_rad: FloatArray
    first_target_cam_m: FloatArray | None


def ur_joint_order(names: list[str] | tuple[str, ...]) -> tuple[int, ...] | None:
    """For each UR joint (``shoulder_pan_joint`` … ``wrist_3_joint``) its index in ``names`` (exact, or the UR name
    behind a tf prefix such as ``ur_shoulder_pan_joint``); None when one is missing."""
    order = []
    for ur in rosmsg.UR_JOINT_NAMES:
        hits = [i for i, n in enumerate(names) if n == ur] or [i for i, n in enumerate(names) if str(n).endswith(ur)]
        if not hits:
            return None
        order.append(hits[0])
    return tuple(order)


def _stamp_ns(msg: Any, log_ns: int) -> int:
    """A message's header stamp in ns (its log time when the header is unstamped)."""
    ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return ns if ns > 0 else log_ns


def _profile_of(path: Path, metadata: dict[str, dict[str, str]]) -> tuple[Profile, str]:
    text = metadata.get("follow.profile", {}).get("yaml")
    if not text:
        return Profile(), "default"
    try:
        data = yaml.safe_load(text)
        return profile_from_dict(data), "metadata"
    except (yaml.YAMLError, ConfigError, TypeError, ValueError) as exc:
        why = exc.one_line() if isinstance(exc, FollowError) else str(exc)
        log.warning("%s: its stored profile does not load here (%s); the scene uses the defaults", path, why)
        return Profile(), "default"


def scene_inputs(run_mcap: str | Path, *, profile: Profile | None = None, model: str | URModel | None = None,
                 joint_topic: str | None = None) -> SceneInputs:
    """Find what the scene of ``run_mcap`` is computed from; RecordingError (one line, with a hint) when it has no
    joint states with UR joint names.

    ``profile``: overrides the stored one; ``model``: overrides the profile's arm ("UR5e" or a URModel);
    ``joint_topic``: the JointState topic to use (default: ``/follow/joint_states``, ``/joint_states``, else the
    first JointState topic with UR joint names that is not a command).
    """
    path = Path(run_mcap)
    _check_mcap(path)
    topics: dict[str, str] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    first_log_ns: int | None = None
    first_joint: dict[str, tuple[int, FloatArray, tuple[int, ...]]] = {}  # topic → (stamp ns, q, order)
    not_ur: set[str] = set()
    first_target: tuple[FloatArray, str] | None = None
    info_frame: str | None = None
    wanted_joint = joint_topic
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            schema = schemas.get(record.schema_id)
            topics[record.topic] = schema.name if schema is not None else ""
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            first_log_ns = record.log_time if first_log_ns is None else min(first_log_ns, record.log_time)
            ch = channels.get(record.channel_id)
            if ch is None or ch.message_encoding != "cdr":
                continue
            typename = topics.get(ch.topic, "")
            if typename == rosmsg.JOINT_STATE and ch.topic not in first_joint and ch.topic not in not_ur:
                msg = _decode(record.data, typename)
                order = ur_joint_order(list(msg.name)) if msg is not None else None
                if msg is None or order is None or len(msg.position) <= max(order):
                    not_ur.add(ch.topic)
                else:
                    q = np.asarray(msg.position, dtype=np.float64)[list(order)]
                    first_joint[ch.topic] = (_stamp_ns(msg, record.log_time), q, order)
            elif ch.topic == TARGET_TOPIC and first_target is None and typename == rosmsg.POINT_STAMPED:
                msg = _decode(record.data, typename)
                if msg is not None:
                    p = np.array([msg.point.x, msg.point.y, msg.point.z])
                    if np.all(np.isfinite(p)):
                        first_target = (p, str(msg.header.frame_id))
            elif typename == rosmsg.CAMERA_INFO and info_frame is None:
                msg = _decode(record.data, typename)
                if msg is not None:
                    info_frame = str(msg.header.frame_id) or None
    chosen = _choose_joint_topic(path, topics, first_joint, not_ur, wanted_joint)
    stamp0, q0, order = first_joint[chosen]
    if profile is not None:
        prof, source = profile, "given"
    else:
        prof, source = _profile_of(path, metadata)
    arm = model if isinstance(model, URModel) else model_by_name(model or prof.robot.model)
    camera_frame = (first_target[1] if first_target is not None and first_target[1] else None) or info_frame \
        or scene.DEFAULT_CAMERA_FRAME
    start = min(stamp0, first_log_ns if first_log_ns is not None else stamp0)
    return SceneInputs(path, chosen, order, prof, arm, source, camera_frame.lstrip("/"), topics, start, q0,
                       first_target[0] if first_target is not None else None)


def _decode(data: bytes, typename: str) -> Any:
    try:
        return rosmsg.deserialize(data, typename)
    except Exception:
        return None


def _choose_joint_topic(path: Path, topics: dict[str, str], found: dict[str, Any], not_ur: set[str],
                        wanted: str | None) -> str:
    states = sorted(t for t, s in topics.items() if s == rosmsg.JOINT_STATE)
    hint = ("export needs the arm's joints: a run of `follow replay` or `follow follow`, or an MCAP with "
            f"sensor_msgs/JointState named {', '.join(rosmsg.UR_JOINT_NAMES)}")
    if wanted is not None:
        if wanted in found:
            return wanted
        if wanted not in topics:
            raise RecordingError(f"{path} has no topic {wanted}", f"JointState topics: {', '.join(states) or 'none'}")
        why = "holds no messages" if wanted not in not_ur else "does not name UR's joints"
        raise RecordingError(f"{wanted} in {path} {why}", hint)
    if not found:
        if states:
            raise RecordingError(f"{path} has no joint states with UR joint names (JointState topics: "
                                 f"{', '.join(states)}: empty or other joints)", hint)
        raise RecordingError(f"{path} has no joint states (no sensor_msgs/msg/JointState topic)", hint)
    for topic in JOINT_TOPIC_PREFERENCE:
        if topic in found:
            return topic
    states_not_commands = [t for t in sorted(found) if "command" not in t.lower()]
    return (states_not_commands or sorted(found))[0]


# ---------------------------------------------------------------- output
class _McapSink:
    """The export's MCAP writer: copies the input's records and takes the scene's messages (integer-ns log times;
    the latched scene topics get rosbag2's transient-local QoS in their channel metadata)."""

    def __init__(self, file: IO[bytes]) -> None:
        self.writer = Writer(file, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        self.writer.start(profile="ros2", library=f"follow {__version__} export")
        self._schema_ids: dict[int, int] = {}
        self._channel_ids: dict[int, int] = {}
        self._scene_schemas: dict[str, int] = {}
        self._scene_channels: dict[str, int] = {}
        self.copied = 0

    def copy_schema(self, schema: Schema) -> None:
        if schema.id not in self._schema_ids:
            self._schema_ids[schema.id] = self.writer.register_schema(schema.name, schema.encoding, schema.data)

    def copy_channel(self, channel: Channel, schemas: dict[int, Schema]) -> None:
        if channel.id in self._channel_ids:
            return
        sid = 0
        if channel.schema_id != 0 and channel.schema_id in schemas:
            self.copy_schema(schemas[channel.schema_id])
            sid = self._schema_ids[channel.schema_id]
        self._channel_ids[channel.id] = self.writer.register_channel(channel.topic, channel.message_encoding, sid,
                                                                     dict(channel.metadata))

    def copy_message(self, message: Message) -> None:
        cid = self._channel_ids.get(message.channel_id)
        if cid is None:
            return
        self.writer.add_message(cid, message.log_time, message.data, message.publish_time, message.sequence)
        self.copied += 1

    def write_cdr_ns(self, topic: str, typename: str, data: bytes, log_ns: int) -> None:
        cid = self._scene_channels.get(topic)
        if cid is None:
            sid = self._scene_schemas.get(typename)
            if sid is None:
                sid = self.writer.register_schema(typename, "ros2msg", rosmsg.msgdef(typename).encode())
                self._scene_schemas[typename] = sid
            meta = {"offered_qos_profiles": scene.LATCHED_QOS_YAML} if topic in scene.LATCHED_TOPICS else {}
            cid = self.writer.register_channel(topic, "cdr", sid, meta)
            self._scene_channels[topic] = cid
        self.writer.add_message(cid, max(0, log_ns), data, max(0, log_ns))

    def write_cdr(self, topic: str, typename: str, data: bytes, stamp_s: float) -> None:
        self.write_cdr_ns(topic, typename, data, round(stamp_s * 1e9))


@dataclass
class ExportSummary:
    """What :func:`export_scene` wrote.

    Attributes:
        output: the exported MCAP.
        joint_topic, model, camera_frame: what the scene was computed from; ``camera``: "extrinsic", "virtual"
            (the relative mapping's virtual camera) or "none" (no target, no extrinsic: the cloud is not placed).
        profile_source: "given", "metadata" or "default".
        copied_messages: messages copied from the input; ``replaced_topics``: input topics not copied because the
            scene writes them.
        scene_messages, scene_bytes: per scene topic, messages and serialised (CDR) bytes written.
        duration_s: first to last joint state, s.
        input_bytes, output_bytes: the two files' sizes.
        clouds_from: where the cloud's depth came from ("" when there is no cloud).
    """

    output: Path
    joint_topic: str
    model: str
    camera_frame: str
    camera: str
    profile_source: str
    copied_messages: int = 0
    replaced_topics: list[str] = field(default_factory=list)
    scene_messages: dict[str, int] = field(default_factory=dict)
    scene_bytes: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0
    input_bytes: int = 0
    output_bytes: int = 0
    clouds_from: str = ""

    @property
    def scene_bytes_per_s(self) -> float:
        """Serialised scene bytes per second of the run (before chunk compression)."""
        return sum(self.scene_bytes.values()) / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def added_file_bytes_per_s(self) -> float:
        """How much bigger the file got per second of the run (after compression)."""
        return (self.output_bytes - self.input_bytes) / self.duration_s if self.duration_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"output": str(self.output), "joint_topic": self.joint_topic, "model": self.model,
                "camera_frame": self.camera_frame, "camera": self.camera, "profile_source": self.profile_source,
                "copied_messages": self.copied_messages, "replaced_topics": list(self.replaced_topics),
                "scene_messages": dict(self.scene_messages), "scene_bytes": dict(self.scene_bytes),
                "duration_s": self.duration_s, "input_bytes": self.input_bytes, "output_bytes": self.output_bytes,
                "scene_bytes_per_s": self.scene_bytes_per_s, "added_file_bytes_per_s": self.added_file_bytes_per_s,
                "clouds_from": self.clouds_from}


class DepthClouds:
    """The depth frames of ``source`` (or of the input itself when it has depth; none otherwise), handed out in
    stamp order as the input's pass reaches their time (:meth:`until`)."""

    def __init__(self, source: Path | None, inputs: SceneInputs) -> None:
        self.source = ""
        self.frame_id = inputs.camera_frame
        self.depth_topic = ""
        self.info_topic = ""
        self._frames: Iterator[DepthFrame] | None = None
        self._pending: DepthFrame | None = None
        candidates = [source] if source is not None else [inputs.path]
        for path in candidates:
            try:
                reader = open_recording(path)
            except (RecordingError, ConfigError) as exc:
                if source is not None:
                    raise RecordingError(f"no clouds from {path}: {exc.one_line()}",
                                         "give a recording with depth frames and camera info, or none") from None
                return  # a run without depth: no cloud
            self.source = str(path)
            self.frame_id = reader.info.frame_id
            self.depth_topic = base_image_topic(reader.depth_topic)
            self.info_topic = reader.info_topic or self.depth_topic.rsplit("/", 1)[0] + "/camera_info"
            self._frames = iter(reader.frames())
            self._pending = next(self._frames, None)
            return

    def until(self, ns: int) -> Iterator[DepthFrame]:
        """The frames stamped at or before ``ns``, in order."""
        while self._pending is not None and round(self._pending.stamp_s * 1e9) <= ns:
            frame = self._pending
            self._pending = next(self._frames, None) if self._frames is not None else None
            yield frame


def _feed_clouds(writer: scene.SceneWriter, clouds: DepthClouds, ns: int, depth_sink: _McapSink | None = None) -> None:
    """Clouds (rate-limited by the writer) of the depth frames up to ``ns``; with ``depth_sink`` every frame and its
    camera info are copied too (a raw 16UC1 / 32FC1 Image on the recording's image topic)."""
    for frame in clouds.until(ns):
        if depth_sink is not None:
            frame_ns = scene.stamp_ns(frame.stamp_s)
            depth_sink.write_cdr_ns(clouds.info_topic, rosmsg.CAMERA_INFO,
                                    rosmsg.camera_info_cdr(frame.info, frame.stamp_s), frame_ns)
            depth_sink.write_cdr_ns(clouds.depth_topic, rosmsg.IMAGE, rosmsg.join_parts(rosmsg.image_cdr_parts(frame)),
                                    frame_ns)
        if writer.cloud_due(frame.stamp_s):
            writer.cloud(frame.stamp_s, depth_to_points(frame.depth_m(), frame.info))


def export_scene(run_mcap: str | Path, out_mcap: str | Path, *, force: bool = False, profile: Profile | None = None,
                 model: str | URModel | None = None, joint_topic: str | None = None,
                 depth_recording: str | Path | None = None, copy_depth: bool = False, joint_rate_hz: float = 50.0,
                 cloud_rate_hz: float = 10.0, cloud_stride: int = 4, cloud_max_points: int = 20_000,
                 marker_diameter_m: float = 0.03) -> ExportSummary:
    """Copy ``run_mcap`` to ``out_mcap`` with the 3-D scene topics added (module docstring).

    Args:
        run_mcap: a run (``follow replay`` / ``follow follow``) or any MCAP with UR joint states.
        out_mcap: the output MCAP; refused when it exists unless ``force``, or when it is the input.
        profile: use this profile instead of the stored one (``mapping`` places the camera, ``robot.model`` the arm).
        model: the arm ("UR10e", or a URModel), over the profile's.
        joint_topic: the JointState topic (default: chosen as :func:`scene_inputs` says).
        depth_recording: the recording whose depth gives the cloud (default: the input's own depth, if any).
        copy_depth: also copy ``depth_recording``'s depth frames and camera info into the output (every frame, as a
            raw Image on its image topic: ≈ 200 KB a Kinect v2 frame), for Foxglove's Image panel.
        joint_rate_hz: at most this many ``/tf`` a second (0: one per joint state).
        cloud_rate_hz, cloud_stride, cloud_max_points: the cloud's rate (Hz), pixel stride and size cap.
        marker_diameter_m: the target and goal spheres, m.

    Returns:
        An :class:`ExportSummary` (topics, bytes per second the scene adds).

    Raises:
        RecordingError: unreadable input, no UR joint states (one line with a hint), output not writable.
    """
    src = Path(run_mcap)
    out = Path(out_mcap)
    inputs = scene_inputs(src, profile=profile, model=model, joint_topic=joint_topic)
    if out.exists() and out.resolve() == src.resolve():
        raise RecordingError(f"the export would overwrite its input {src}", "choose another output path")
    check_writable(out, force)
    clouds = DepthClouds(Path(depth_recording) if depth_recording is not None else None, inputs)
    replaced = sorted(t for t in inputs.topics if t in scene.SCENE_TOPICS)
    if copy_depth and depth_recording is not None and clouds.depth_topic in inputs.topics:
        raise RecordingError(f"{src} has its own {clouds.depth_topic}: copying {depth_recording}'s would double it",
                             "export without copy_depth")
    tmp = out.with_name(out.name + ".part")
    try:
        with open(tmp, "wb") as f:
            sink = _McapSink(f)
            writer = scene.SceneWriter(sink, inputs.profile, inputs.model, camera_frame=inputs.camera_frame,
                                       joint_rate_hz=joint_rate_hz, cloud_rate_hz=cloud_rate_hz,
                                       cloud_stride=cloud_stride, cloud_max_points=cloud_max_points,
                                       marker_diameter_m=marker_diameter_m)
            writer.start(scene.ros_time(inputs.start_ns), inputs.q_start_rad, inputs.first_target_cam_m)
            depth_sink = sink if copy_depth and depth_recording is not None else None
            first_ns, last_ns = _copy_and_add(inputs, sink, writer, clouds, set(replaced), depth_sink)
            _feed_clouds(writer, clouds, last_ns, depth_sink)
            sink.writer.add_metadata("follow.scene", {
                "software": f"follow {__version__}", "source": str(src), "joint_topic": inputs.joint_topic,
                "model": inputs.model.name, "camera_frame": inputs.camera_frame,
                "camera": _camera_kind(writer), "profile_source": inputs.profile_source,
                "joint_rate_hz": str(joint_rate_hz), "cloud_rate_hz": str(cloud_rate_hz), "clouds_from": clouds.source})
            sink.writer.finish()  # type: ignore[no-untyped-call]
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"writing {out} failed: {os_error_text(exc)}", "free disk space or choose another path") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ExportSummary(output=out, joint_topic=inputs.joint_topic, model=inputs.model.name,
                         camera_frame=inputs.camera_frame, camera=_camera_kind(writer),
                         profile_source=inputs.profile_source, copied_messages=sink.copied, replaced_topics=replaced,
                         scene_messages=dict(writer.messages), scene_bytes=dict(writer.bytes),
                         duration_s=max(0.0, (last_ns - first_ns) * 1e-9), input_bytes=src.stat().st_size,
                         output_bytes=out.stat().st_size, clouds_from=clouds.source)


def _camera_kind(writer: scene.SceneWriter) -> str:
    if writer.placement is None:
        return "none"
    return "virtual" if writer.placement.virtual else "extrinsic"


@dataclass(frozen=True)
class SceneEvent:
    """One input message the scene is computed from: ``kind`` "joints" (``value`` q (6,) rad, UR order), "target"
    (the target (3,) m, camera frame) or "goal" (the goal position (3,) m, ``base``); ``ns`` its header stamp."""

    kind: str
    ns: int
    value: FloatArray


Record = Schema | Channel | Message | Metadata | Attachment


def iter_records(inputs: SceneInputs) -> Iterator[tuple[Record, Channel | None, SceneEvent | None]]:
    """Every record of the input in file order, with its channel (messages) and the scene event it carries."""
    channels: dict[int, Channel] = {}
    order = list(inputs.joint_order)
    for record in _records(inputs.path):
        if isinstance(record, Channel):
            channels[record.id] = record
        if not isinstance(record, Message):
            yield record, None, None
            continue
        ch = channels.get(record.channel_id)
        event: SceneEvent | None = None
        if ch is not None and ch.message_encoding == "cdr":
            typename = inputs.topics.get(ch.topic, "")
            if ch.topic == inputs.joint_topic:
                msg = _decode(record.data, rosmsg.JOINT_STATE)
                if msg is not None and len(msg.position) > max(order):
                    event = SceneEvent("joints", _stamp_ns(msg, record.log_time),
                                       np.asarray(msg.position, dtype=np.float64)[order])
            elif ch.topic == TARGET_TOPIC and typename == rosmsg.POINT_STAMPED:
                msg = _decode(record.data, typename)
                if msg is not None:
                    event = SceneEvent("target", _stamp_ns(msg, record.log_time),
                                       np.array([msg.point.x, msg.point.y, msg.point.z]))
            elif ch.topic == GOAL_TOPIC and typename == rosmsg.POSE_STAMPED:
                msg = _decode(record.data, typename)
                if msg is not None:
                    pos = msg.pose.position
                    event = SceneEvent("goal", _stamp_ns(msg, record.log_time), np.array([pos.x, pos.y, pos.z]))
        yield record, ch, event


def _copy_and_add(inputs: SceneInputs, sink: _McapSink, writer: scene.SceneWriter, clouds: DepthClouds,
                  replaced: set[str], depth_sink: _McapSink | None) -> tuple[int, int]:
    """The copy pass: every record copied (but ``replaced`` topics), the scene written beside the joint states,
    targets and goals. Returns the first and last joint-state stamps, ns."""
    schemas: dict[int, Schema] = {}
    first_ns: int | None = None
    last_ns = inputs.start_ns
    for record, ch, event in iter_records(inputs):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.topic not in replaced:
                sink.copy_channel(record, schemas)
        elif isinstance(record, Metadata):
            sink.writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            sink.writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                       record.data)
        elif isinstance(record, Message):
            if ch is None or ch.topic in replaced:
                continue
            sink.copy_message(record)
            _feed_clouds(writer, clouds, record.log_time, depth_sink)
            if event is None:
                continue
            stamp = scene.ros_time(event.ns)
            if event.kind == "joints":
                writer.joint_state(stamp, event.value)
                first_ns = event.ns if first_ns is None else min(first_ns, event.ns)
                last_ns = max(last_ns, event.ns)
            elif event.kind == "target":
                writer.target(stamp, event.value)
            elif event.kind == "goal":
                writer.goal(stamp, event.value)
    return (first_ns if first_ns is not None else inputs.start_ns), last_ns
