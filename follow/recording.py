"""MCAP recordings and runs: standard ROS 2 MCAP (ros2msg schemas, CDR messages, zstd chunks).

A *recording* holds depth images + camera info (iai_kinect2 topic names by default) and, for synthetic sessions, the
true fingertip. A *run* holds what the engine did: targets, goals, TCP poses, joint states, timings, safety events.
Both store the resolved profile and the software version as MCAP metadata.

Writers flush a chunk at least every ``flush_interval_s`` so a killed process loses at most that much; readers stream
the file and stop cleanly at the last complete record of a truncated file.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from follow import __version__, rosmsg
from follow.errors import ConfigError, RecordingError
from follow.frames import CameraInfo, DepthFrame, FloatArray

log = logging.getLogger(__name__)

TRUE_TIP_TOPIC = "/follow/true_tip"
REFERENCE_POSE_TOPIC = "/follow/reference_tcp_pose"


def check_writable(path: Path, force: bool) -> None:
    """Fail before any capture starts when ``path`` cannot be written (exists without force, bad directory)."""
    if path.exists() and not force:
        raise RecordingError(f"{path} already exists", "pass --force to overwrite it, or choose another -o path")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create directory {parent}: {exc.strerror}", "choose a writable -o path") from None
    if not os.access(parent, os.W_OK):
        raise RecordingError(f"directory {parent} is not writable", "choose a writable -o path")


class McapRecorder:
    """Writes ROS 2 messages to an MCAP file (zstd chunks, flushed at least every ``flush_interval_s``).

    Args:
        path: output file; refused when it exists unless ``force``.
        metadata: MCAP metadata records written at the start (name → string map).
        flush_interval_s: longest time (wall clock) a message waits in an unwritten chunk.
    """

    def __init__(self, path: str | Path, *, force: bool = False, metadata: dict[str, dict[str, str]] | None = None,
                 flush_interval_s: float = 1.0, chunk_size: int = 4 * 1024 * 1024) -> None:
        self.path = Path(path)
        check_writable(self.path, force)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}", "choose a writable -o path") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=f"follow {__version__}")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._closed = False
        self.message_count = 0
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, data)

    def _channel(self, topic: str, typename: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(typename)
            if sid is None:
                sid = self._writer.register_schema(typename, "ros2msg", rosmsg.msgdef(typename).encode())
                self._schemas[typename] = sid
            cid = self._writer.register_channel(topic, "cdr", sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, typename: str, msg: Any, stamp_s: float) -> None:
        """Write one message, logged at ``stamp_s`` (seconds, the recording's clock)."""
        ns = max(0, round(stamp_s * 1e9))
        try:
            self._writer.add_message(self._channel(topic, typename), ns, rosmsg.serialize(msg, typename), ns)
            self.message_count += 1
            now = time.monotonic()
            if now - self._last_flush >= self._flush_interval_s:
                self._writer.flush()  # type: ignore[no-untyped-call]
                self._last_flush = now
        except OSError as exc:
            raise RecordingError(f"writing {self.path} failed: {exc.strerror}",
                                 "free disk space or choose another path; what was flushed so far is readable") from None

    def write_depth(self, frame: DepthFrame, depth_topic: str, info_topic: str) -> None:
        """Write a depth image and its camera info at the frame's stamp."""
        self.write(info_topic, rosmsg.CAMERA_INFO, rosmsg.camera_info_msg(frame.info, frame.stamp_s), frame.stamp_s)
        self.write(depth_topic, rosmsg.IMAGE, rosmsg.image_msg(frame), frame.stamp_s)

    def write_point(self, topic: str, stamp_s: float, p_m: FloatArray, frame_id: str) -> None:
        """Write a geometry_msgs/PointStamped (metres)."""
        self.write(topic, rosmsg.POINT_STAMPED, rosmsg.point_msg(stamp_s, p_m, frame_id), stamp_s)

    def write_pose(self, topic: str, stamp_s: float, T: FloatArray, frame_id: str = "base") -> None:
        """Write a geometry_msgs/PoseStamped from a 4×4 transform (metres)."""
        self.write(topic, rosmsg.POSE_STAMPED, rosmsg.pose_msg(stamp_s, T, frame_id), stamp_s)

    def write_joints(self, topic: str, stamp_s: float, q_rad: FloatArray, qd_rad_s: FloatArray | None = None) -> None:
        """Write a sensor_msgs/JointState (rad, rad/s)."""
        self.write(topic, rosmsg.JOINT_STATE, rosmsg.joint_state_msg(stamp_s, q_rad, qd_rad_s), stamp_s)

    def write_diagnostic(self, topic: str, stamp_s: float, name: str, message: str, values: dict[str, str],
                         level: int = 0) -> None:
        """Write a diagnostic_msgs/DiagnosticStatus (timings, safety events)."""
        self.write(topic, rosmsg.DIAGNOSTIC_STATUS, rosmsg.diagnostic_msg(name, message, values, level), stamp_s)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add an MCAP metadata record (e.g. the end-of-session summary)."""
        self._writer.add_metadata(name, data)

    def close(self) -> None:
        """Finish the file (summary, indexes); safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
        finally:
            self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def session_metadata(kind: str, profile_yaml: str, extra: dict[str, str] | None = None) -> dict[str, dict[str, str]]:
    """The metadata every recording and run carries: software version, kind, profile."""
    info = {"software": f"follow {__version__}", "kind": kind,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    info.update(extra or {})
    return {"follow": info, "follow.profile": {"yaml": profile_yaml}}


# ---------------------------------------------------------------- reading
@dataclass
class McapIndex:
    """What an MCAP holds: topics with their schema names and message counts, and its metadata."""

    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False


def _open_error(path: Path, exc: BaseException) -> RecordingError:
    return RecordingError(f"{path} is not a readable MCAP file ({type(exc).__name__}: {exc})",
                          "check the path; if it was cut short, re-record or use the part that `follow replay` can read")


def _check_file(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f"{path} does not exist", "check the path")
    if not path.is_file():
        raise RecordingError(f"{path} is not a file", "give the path of an .mcap file")
    with open(path, "rb") as f:
        head = f.read(8)
    if head != b"\x89MCAP0\r\n":
        raise RecordingError(f"{path} is not an MCAP file (bad magic bytes)",
                             "give an .mcap recording, or convert it with `follow import`")


def index_mcap(path: str | Path) -> McapIndex:
    """Topics, schemas, counts and metadata, from the summary when present, else by streaming the file."""
    p = Path(path)
    _check_file(p)
    out = McapIndex()
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None and summary.channels:
                for cid, ch in summary.channels.items():
                    schema = summary.schemas.get(ch.schema_id)
                    out.topics[ch.topic] = schema.name if schema else ""
                    out.counts[ch.topic] = summary.statistics.channel_message_counts.get(cid, 0)
                for md in reader.iter_metadata():
                    out.metadata[md.name] = dict(md.metadata)
                return out
    except (McapError, OSError, ValueError, KeyError, EOFError, AssertionError, IndexError):
        pass  # fall back to streaming below
    for record in _stream_records(p, out):
        if isinstance(record, Message):
            pass
    return out


def _stream_records(path: Path, index: McapIndex | None = None) -> Iterator[Any]:
    """Stream every record; stop at the end of the readable part of a truncated or corrupt file."""
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed in finally
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}", "check the path and permissions") from None
    try:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30)
        records = iter(reader.records)
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception as exc:
                if index is not None:
                    index.truncated = True
                log.warning("%s: stopped reading at a damaged or incomplete record (%s)", path, exc)
                return
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                if index is not None:
                    schema = schemas.get(record.schema_id)
                    index.topics[record.topic] = schema.name if schema else ""
                    index.counts.setdefault(record.topic, 0)
            elif isinstance(record, Metadata):
                if index is not None:
                    index.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    continue
                if index is not None:
                    index.counts[ch.topic] = index.counts.get(ch.topic, 0) + 1
                yield ch, schemas.get(ch.schema_id), record
    finally:
        f.close()


def iter_messages(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, str, float, Any]]:
    """Decoded ROS 2 messages ``(topic, typename, log_time_s, msg)`` in file order; undecodable messages skipped."""
    p = Path(path)
    _check_file(p)
    bad: dict[str, int] = {}
    for item in _stream_records(p):
        ch, schema, message = item
        if topics is not None and ch.topic not in topics:
            continue
        if schema is None or ch.message_encoding != "cdr" or schema.encoding != "ros2msg":
            continue
        try:
            msg = rosmsg.deserialize(message.data, schema.name)
        except Exception:
            bad[ch.topic] = bad.get(ch.topic, 0) + 1
            continue
        yield ch.topic, schema.name, message.log_time * 1e-9, msg
    for topic, n in bad.items():
        log.warning("%s: %d messages on %s could not be decoded and were skipped", p, n, topic)


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """MCAP metadata records by name."""
    return index_mcap(path).metadata


def profile_yaml_of(path: str | Path) -> str | None:
    """The resolved profile stored in a recording or run, if any."""
    return read_metadata(path).get("follow.profile", {}).get("yaml")


# ---------------------------------------------------------------- depth recordings
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


def choose_depth_topic(index: McapIndex, path: Path, depth_topic: str | None) -> tuple[str, str | None]:
    """Pick the depth Image topic and its CameraInfo topic by schema (``depth_topic`` forces the choice)."""
    images = [t for t, s in index.topics.items() if s == rosmsg.IMAGE]
    infos = [t for t, s in index.topics.items() if s == rosmsg.CAMERA_INFO]
    if depth_topic is not None:
        if depth_topic not in index.topics:
            raise ConfigError(f"--depth-topic {depth_topic!r} is not in {path}",
                              f"topics found: {', '.join(sorted(index.topics)) or 'none'}")
        if index.topics[depth_topic] != rosmsg.IMAGE:
            raise ConfigError(f"topic {depth_topic!r} in {path} is {index.topics[depth_topic] or 'schemaless'}, not an Image",
                              f"depth Image topics: {', '.join(images) or 'none'}")
        chosen = depth_topic
    else:
        if not images:
            listing = ", ".join(f"{t} ({s or 'no schema'})" for t, s in sorted(index.topics.items())) or "none"
            raise RecordingError(f"{path} has no depth image topic (sensor_msgs/msg/Image)", f"topics found: {listing}")
        candidates = [t for t in images if "depth" in t.lower()] or images
        if len(candidates) > 1:
            raise ConfigError(f"{path} has several image topics: {', '.join(candidates)}",
                              "choose one with --depth-topic")
        chosen = candidates[0]
    parent = chosen.rsplit("/", 1)[0]
    same_ns = [t for t in infos if t.rsplit("/", 1)[0] == parent]
    info_topic = (same_ns or infos)[0] if (same_ns or infos) else None
    return chosen, info_topic


class RecordingReader:
    """Depth frames from any ROS 2 MCAP holding ``sensor_msgs/Image`` depth plus ``CameraInfo``."""

    def __init__(self, path: str | Path, depth_topic: str | None = None) -> None:
        self.path = Path(path)
        self.index = index_mcap(self.path)
        self.depth_topic, self.info_topic = choose_depth_topic(self.index, self.path, depth_topic)
        self.metadata = self.index.metadata
        self.skipped_frames = 0
        self._info = self._first_info()

    def _first_info(self) -> CameraInfo:
        if self.info_topic is None:
            raise RecordingError(f"{self.path} has depth on {self.depth_topic} but no CameraInfo topic",
                                 "record the camera_info topic too, or import the file with intrinsics (`follow import`)")
        for _, _, _, msg in iter_messages(self.path, {self.info_topic}):
            info = rosmsg.camera_info_from_msg(msg)
            if info.fx > 0 and info.fy > 0 and info.width > 0 and info.height > 0:
                return info
        raise RecordingError(f"{self.path}: {self.info_topic} holds no usable CameraInfo (K is zero or missing)",
                             "re-record with a calibrated camera_info, or import with intrinsics (`follow import`)")

    @property
    def info(self) -> CameraInfo:
        """Intrinsics from the first valid CameraInfo."""
        return self._info

    @property
    def frame_count(self) -> int:
        """Number of depth messages (from the summary, or counted while streaming)."""
        return self.index.counts.get(self.depth_topic, 0)

    def frames(self) -> Iterator[DepthFrame]:
        """Depth frames in file order, stamped by the image header (falls back to the log time when zero).

        Frames whose size disagrees with the camera info, or with an unsupported encoding, are skipped and counted.
        A ``true_tip_m`` is attached when the recording carries the synthetic ground truth.
        """
        info = self._info
        truth: dict[int, FloatArray] = {}
        topics = {self.depth_topic, TRUE_TIP_TOPIC}
        if self.info_topic:
            topics.add(self.info_topic)
        index = 0
        for topic, _, log_s, msg in iter_messages(self.path, topics):
            if topic == TRUE_TIP_TOPIC:
                truth[round(rosmsg.stamp_of(msg) * 1e6)] = np.array([msg.point.x, msg.point.y, msg.point.z])
                continue
            if topic == self.info_topic:
                candidate = rosmsg.camera_info_from_msg(msg)
                if candidate.fx > 0 and candidate.width > 0:
                    info = candidate
                continue
            try:
                depth, unit = rosmsg.depth_from_image(msg)
            except ValueError as exc:
                self.skipped_frames += 1
                log.warning("%s: skipping a depth frame: %s", self.path, exc)
                continue
            if depth.shape != (info.height, info.width):
                self.skipped_frames += 1
                log.warning("%s: skipping a %dx%d depth frame (camera info says %dx%d)", self.path,
                            depth.shape[1], depth.shape[0], info.width, info.height)
                continue
            stamp = rosmsg.stamp_of(msg) or log_s
            key = round(stamp * 1e6)
            yield DepthFrame(stamp_s=stamp, depth=depth, depth_unit_m=unit, info=info,
                             true_tip_m=truth.pop(key, None), index=index)
            index += 1


def open_recording(path: str | Path, depth_topic: str | None = None) -> RecordingReader:
    """Open a depth recording (any ROS 2 MCAP with depth Image + CameraInfo)."""
    return RecordingReader(path, depth_topic)


def metadata_json(path: str | Path) -> str:
    """Metadata as JSON text (for `--json` outputs)."""
    return json.dumps(read_metadata(path), indent=2)
