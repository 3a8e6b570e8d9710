"""Reading MCAP recordings and runs: index, message stream, metadata and depth frames. Readers stream the file and
stop cleanly at the last complete record of a truncated file."""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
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
from follow.formats.topics import (
    COMPRESSED_DEPTH_SUFFIX,
    TRUE_TIP_TOPIC,
    base_image_topic,
    compressed_depth_topic,
)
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


# ---------------------------------------------------------------- which topics hold the depth
KINECT2_DEPTH_TOPIC = "/kinect2/sd/image_depth_rect"
KINECT2_POINTS_TOPIC = "/kinect2/sd/points"
# iai_kinect2's depth, best first: the rectified Image, its compressedDepth, the organized cloud of the same pixels
KINECT2_DEPTH_TOPICS = (KINECT2_DEPTH_TOPIC, compressed_depth_topic(KINECT2_DEPTH_TOPIC), KINECT2_POINTS_TOPIC)
DEPTH_TYPES = (rosmsg.IMAGE, rosmsg.COMPRESSED_IMAGE, rosmsg.POINT_CLOUD2)


def _listing(topics: Mapping[str, str]) -> str:
    return ", ".join(f"{t} ({s or 'no schema'})" for t, s in sorted(topics.items())) or "none"


def _named_depth(topic: str) -> bool:
    return "depth" in topic.lower()


def choose_depth_topic(topics: Mapping[str, str], forced: str | None = None, source: str | Path = "the recording") -> str:
    """The depth topic of a recording, by schema over ``topics`` (topic → type name): the one rule of `follow replay`,
    `follow view` and `follow import`, whatever the container (MCAP, ROS 1 or ROS 2 bag).

    ``forced`` (``--depth-topic``) must be a ``sensor_msgs/Image``, ``CompressedImage`` or ``PointCloud2`` topic.
    Otherwise the first of these that exists: iai_kinect2's depth (:data:`KINECT2_DEPTH_TOPICS`, in that order), the
    Image named as depth, the CompressedImage named as depth (``…/compressedDepth`` before other transports), the
    PointCloud2, the Image whatever its name. Several at the first step that has any are a ConfigError that names
    them (choose with ``--depth-topic``). A PointCloud2 is a depth source for the importer only: the MCAP reader
    refuses it with a hint to `follow import`.
    """
    if forced is not None:
        if forced not in topics:
            raise ConfigError(f"--depth-topic {forced!r} is not in {source}", f"topics found: {_listing(topics)}")
        if topics[forced] not in DEPTH_TYPES:
            depth = sorted(t for t, s in topics.items() if s in DEPTH_TYPES)
            raise ConfigError(f"topic {forced!r} in {source} is {topics[forced] or 'schemaless'}, not an Image, "
                              f"CompressedImage or PointCloud2", f"depth topics: {', '.join(depth) or 'none'}")
        return forced
    for preferred in KINECT2_DEPTH_TOPICS:
        if topics.get(preferred) in DEPTH_TYPES:
            return preferred
    images = sorted(t for t, s in topics.items() if s == rosmsg.IMAGE)
    compressed = sorted(t for t, s in topics.items() if s == rosmsg.COMPRESSED_IMAGE)
    clouds = sorted(t for t, s in topics.items() if s == rosmsg.POINT_CLOUD2)
    depth_compressed = [t for t in compressed if _named_depth(t)]
    steps = ([t for t in images if _named_depth(t)],
             [t for t in depth_compressed if t.endswith(COMPRESSED_DEPTH_SUFFIX)] or depth_compressed, clouds)
    for candidates in steps:
        if len(candidates) == 1:
            return candidates[0]
        if len(candidates) > 1:
            raise ConfigError(f"{source} has several depth topics: {', '.join(candidates)}",
                              "choose one with --depth-topic")
    if len(images) == 1:
        return images[0]
    if images:
        raise ConfigError(f"{source} has image topics but none is named as depth: {', '.join(images)}",
                          "choose the depth one with --depth-topic")
    hint = f"topics found: {_listing(topics)}"
    if compressed:
        hint += "; a CompressedImage of depth is found when its topic says depth, else choose it with --depth-topic"
    raise RecordingError(f"{source} has no depth (no sensor_msgs/msg/Image or PointCloud2 topic)", hint)


def choose_info_topic(topics: Mapping[str, str], depth_topic: str, forced: str | None = None,
                      source: str | Path = "the recording") -> str | None:
    """The ``sensor_msgs/CameraInfo`` topic of ``depth_topic``: ``forced`` (``--info-topic``), else the one in the
    namespace of the image under the depth topic's transport (``…/image_depth_rect/compressedDepth`` →
    ``…/camera_info``), else the only one; None when there is none, or several elsewhere."""
    infos = sorted(t for t, s in topics.items() if s == rosmsg.CAMERA_INFO)
    if forced is not None:
        if topics.get(forced) != rosmsg.CAMERA_INFO:
            raise ConfigError(f"--info-topic {forced!r} is not a CameraInfo topic of {source}",
                              f"CameraInfo topics: {', '.join(infos) or 'none'}")
        return forced
    parent = base_image_topic(depth_topic).rsplit("/", 1)[0]
    same_ns = [t for t in infos if t.rsplit("/", 1)[0] == parent]
    if same_ns:
        return same_ns[0]
    return infos[0] if len(infos) == 1 else None


class RecordingReader:
    """Depth frames from any ROS 2 MCAP holding depth (``sensor_msgs/Image``, or ``sensor_msgs/CompressedImage``
    compressedDepth rvl/png or 16-bit png) plus ``CameraInfo``."""

    def __init__(self, path: str | Path, depth_topic: str | None = None) -> None:
        self.path = Path(path)
        self.index = index_mcap(self.path)
        self.depth_topic = choose_depth_topic(self.index.topics, depth_topic, self.path)
        self.depth_type = self.index.topics[self.depth_topic]
        if self.depth_type == rosmsg.POINT_CLOUD2:
            raise RecordingError(f"{self.path} holds its depth as a PointCloud2 ({self.depth_topic})",
                                 f"convert it into depth images with `follow import {self.path} -o REC.mcap`")
        self.info_topic = choose_info_topic(self.index.topics, self.depth_topic, None, self.path)
        self.metadata = self.index.metadata
        self.skipped_frames = 0
        self._info = self._first_info()

    def _first_info(self) -> CameraInfo:
        if self.info_topic is None:
            infos = sorted(t for t, s in self.index.topics.items() if s == rosmsg.CAMERA_INFO)
            if infos:
                raise RecordingError(f"{self.path} has depth on {self.depth_topic} and several CameraInfo topics, none "
                                     f"in its namespace: {', '.join(infos)}",
                                     f"choose one: `follow import {self.path} -o REC.mcap --info-topic TOPIC`")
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
