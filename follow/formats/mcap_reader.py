"""Reading MCAP recordings and runs: index, message stream, metadata and depth frames. Readers stream the file and
stop cleanly at the last complete record of a truncated file."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from follow.errors import ConfigError, RecordingError
from follow.formats import rosmsg
from follow.formats.topics import COMPRESSED_DEPTH_SUFFIX, DEPTH_IMAGE_TYPES, TRUE_TIP_TOPIC, base_image_topic
from follow.frames import CameraInfo, DepthFrame, FloatArray

log = logging.getLogger(__name__)


# ---------------------------------------------------------------- reading
@dataclass
class McapIndex:
    """What an MCAP holds: topics with their schema names and message counts, and its metadata."""

    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False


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
    for _ in _stream_records(p, out):  # streaming fills `out`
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
                why = str(exc) or "the file ends inside a record: it was cut short"
                log.warning("%s: stopped reading at a damaged or incomplete record (%s)", path, why)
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


def choose_depth_topic(index: McapIndex, path: Path, depth_topic: str | None) -> tuple[str, str | None]:
    """Pick the depth topic and its CameraInfo topic by schema (``depth_topic`` forces the choice).

    Depth is a ``sensor_msgs/Image`` or a ``sensor_msgs/CompressedImage`` (compressedDepth rvl/png, 16-bit png). A
    raw Image is preferred; a CompressedImage is chosen when it is the only depth (e.g. iai_kinect2's
    ``…/image_depth_rect/compressedDepth``). The CameraInfo is the one beside the base image topic.
    """
    images = [t for t, s in index.topics.items() if s == rosmsg.IMAGE]
    compressed = [t for t, s in index.topics.items() if s == rosmsg.COMPRESSED_IMAGE]
    infos = [t for t, s in index.topics.items() if s == rosmsg.CAMERA_INFO]
    if depth_topic is not None:
        if depth_topic not in index.topics:
            raise ConfigError(f"--depth-topic {depth_topic!r} is not in {path}",
                              f"topics found: {', '.join(sorted(index.topics)) or 'none'}")
        if index.topics[depth_topic] not in DEPTH_IMAGE_TYPES:
            raise ConfigError(f"topic {depth_topic!r} in {path} is {index.topics[depth_topic] or 'schemaless'}, not an Image",
                              f"depth Image / CompressedImage topics: {', '.join(images + compressed) or 'none'}")
        chosen = depth_topic
    else:
        if not images and not compressed:
            listing = ", ".join(f"{t} ({s or 'no schema'})" for t, s in sorted(index.topics.items())) or "none"
            raise RecordingError(f"{path} has no depth image topic (sensor_msgs/msg/Image)", f"topics found: {listing}")
        candidates = [t for t in images if "depth" in t.lower()]
        if not candidates:
            depth_compressed = [t for t in compressed if "depth" in t.lower()]
            candidates = [t for t in depth_compressed if t.endswith(COMPRESSED_DEPTH_SUFFIX)] or depth_compressed
        candidates = candidates or images
        if not candidates:
            raise RecordingError(f"{path} has no depth image topic (only CompressedImage topics not named as depth: "
                                 f"{', '.join(sorted(compressed))})", "choose one with --depth-topic")
        if len(candidates) > 1:
            raise ConfigError(f"{path} has several image topics: {', '.join(candidates)}",
                              "choose one with --depth-topic")
        chosen = candidates[0]
    parent = base_image_topic(chosen).rsplit("/", 1)[0]
    same_ns = [t for t in infos if t.rsplit("/", 1)[0] == parent]
    info_topic = (same_ns or infos)[0] if (same_ns or infos) else None
    return chosen, info_topic


class RecordingReader:
    """Depth frames from any ROS 2 MCAP holding depth (``sensor_msgs/Image``, or ``sensor_msgs/CompressedImage``
    compressedDepth rvl/png or 16-bit png) plus ``CameraInfo``."""

    def __init__(self, path: str | Path, depth_topic: str | None = None) -> None:
        self.path = Path(path)
        self.index = index_mcap(self.path)
        self.depth_topic, self.info_topic = choose_depth_topic(self.index, self.path, depth_topic)
        self.depth_type = self.index.topics[self.depth_topic]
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

        Frames whose size disagrees with the camera info, with an unsupported encoding or format, or with a corrupt
        compressed payload, are skipped and counted.
        A ``true_tip_m`` is attached when the recording carries the synthetic ground truth: ``follow record`` writes
        it right after its frame (same stamp), so each frame is held until the next depth message (or the end).
        """
        info = self._info
        truth: dict[int, FloatArray] = {}
        topics = {self.depth_topic, TRUE_TIP_TOPIC}
        if self.info_topic:
            topics.add(self.info_topic)
        index = 0
        pending: DepthFrame | None = None
        pending_key = 0
        for topic, _, log_s, msg in iter_messages(self.path, topics):
            if topic == TRUE_TIP_TOPIC:
                key = round(rosmsg.stamp_of(msg) * 1e6)
                tip = np.array([msg.point.x, msg.point.y, msg.point.z])
                if pending is not None and key == pending_key and pending.true_tip_m is None:
                    pending.true_tip_m = tip
                else:
                    truth[key] = tip
                continue
            if topic == self.info_topic:
                candidate = rosmsg.camera_info_from_msg(msg)
                if candidate.fx > 0 and candidate.width > 0:
                    info = candidate
                continue
            try:
                depth, unit = rosmsg.depth_from_message(msg, self.depth_type)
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
            if pending is not None:
                yield pending
            pending_key = round(stamp * 1e6)
            pending = DepthFrame(stamp_s=stamp, depth=depth, depth_unit_m=unit, info=info,
                                 true_tip_m=truth.pop(pending_key, None), index=index)
            index += 1
        if pending is not None:
            yield pending


def open_recording(path: str | Path, depth_topic: str | None = None) -> RecordingReader:
    """Open a depth recording (any ROS 2 MCAP with depth Image or CompressedImage + CameraInfo)."""
    return RecordingReader(path, depth_topic)
