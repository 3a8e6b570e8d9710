"""MCAP recordings and runs: standard ROS 2 MCAP (ros2msg schemas, CDR messages, zstd chunks).

A *recording* holds depth images + camera info (iai_kinect2 topic names by default) and, for synthetic sessions, the
true fingertip. A *run* holds what the engine did: targets, goals, TCP poses, joint states, timings, safety events.
Both store the resolved profile and the software version as MCAP metadata.

Writers flush a chunk at least every ``flush_interval_s`` so a killed process loses at most that much; readers stream
the file and stop cleanly at the last complete record of a truncated file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import queue
import shutil
import struct
import threading
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader

from follow import __version__, rosmsg
from follow.errors import ConfigError, RecordingError
from follow.frames import CameraInfo, DepthFrame, FloatArray

log = logging.getLogger(__name__)

TRUE_TIP_TOPIC = "/follow/true_tip"
REFERENCE_POSE_TOPIC = "/follow/reference_tcp_pose"
MCAP_MAGIC = b"\x89MCAP0\r\n"


DEFAULT_COMPRESSION_LEVEL = 3  # zstd level per chunk; see bench/recording.py for the size / time trade-off
DEPTH_FORMATS = ("raw", "rvl")
COMPRESSED_DEPTH_SUFFIX = "/compressedDepth"  # image_transport's topic for compressed_depth_image_transport
TRANSPORT_SUFFIXES = (COMPRESSED_DEPTH_SUFFIX, "/compressed")
# Chunk compression per depth format (bench/recording.py: synthetic 512×424 frames handed over at 30 Hz):
#   raw: zstd 3, the long-standing default — 200.7 KB and ≈3.7–5 ms process CPU a frame (no zstd level brings raw
#        millimetres under 150 KB: level 5 gives 183 KB for more CPU);
#   rvl: zstd 1 — uncompressed RVL chunks are 141.3 KB a frame (6 % under the 150 KB target); zstd 1 over them adds
#        ≈0.15 ms CPU a frame and gives 121.5 KB (≈1.4 ms CPU in all): both targets met with margin.
CHUNK_COMPRESSION: dict[str, tuple[str, int]] = {"raw": ("zstd", DEFAULT_COMPRESSION_LEVEL), "rvl": ("zstd", 1)}

Buffer = bytes | bytearray | memoryview


def chunk_compression_for(depth_format: str) -> tuple[str, int]:
    """(chunk compression, zstd level) a recording of ``depth_format`` is written with."""
    if depth_format not in CHUNK_COMPRESSION:
        raise ConfigError(f"depth format {depth_format!r} is unknown", f"use one of: {', '.join(DEPTH_FORMATS)}")
    return CHUNK_COMPRESSION[depth_format]


def compressed_depth_topic(depth_topic: str) -> str:
    """``/kinect2/sd/image_depth_rect`` → ``/kinect2/sd/image_depth_rect/compressedDepth`` (image_transport)."""
    return depth_topic.rstrip("/") + COMPRESSED_DEPTH_SUFFIX


def base_image_topic(topic: str) -> str:
    """The image topic under an image_transport topic: ``…/image_depth_rect/compressedDepth`` → ``…/image_depth_rect``."""
    for suffix in TRANSPORT_SUFFIXES:
        if topic.endswith(suffix) and len(topic) > len(suffix):
            return topic[: -len(suffix)]
    return topic


def _os_error_text(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "the disk is full (No space left on device)"
    if exc.errno == errno.EFBIG:
        return "the file size limit was reached (File too large)"
    return exc.strerror or str(exc)


def check_writable(path: Path, force: bool) -> None:
    """Fail before any capture starts when ``path`` cannot be written (exists without force, bad directory).

    The check really opens the file (permission bits alone say nothing for root or on read-only mounts); a file it
    had to create is removed again.
    """
    if path.exists() and not force:
        raise RecordingError(f"{path} already exists", "pass --force to overwrite it, or choose another -o path")
    if path.is_dir():
        raise RecordingError(f"{path} is a directory", "give a file path for -o, e.g. rec.mcap")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create directory {parent}: {exc.strerror}", "choose a writable -o path") from None
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {_os_error_text(exc)}", "choose a writable -o path") from None
    if not existed:
        path.unlink(missing_ok=True)


def check_free_space(path: Path, needed_bytes: int) -> None:
    """Fail before capture when the file system holding ``path`` has less than ``needed_bytes`` free."""
    parent = path.parent if str(path.parent) else Path(".")
    try:
        free = shutil.disk_usage(parent).free
    except OSError:
        return  # cannot tell: the writer still reports a full disk clearly
    if free < needed_bytes:
        raise RecordingError(f"only {free / 1e6:.0f} MB free on the disk holding {path}, about "
                             f"{needed_bytes / 1e6:.0f} MB needed", "free disk space, record less (--duration), "
                             "or choose another -o path")


def _end(builder: RecordBuilder) -> bytes:
    """The builder's bytes (and a fresh, empty builder)."""
    return bytes(builder.end())  # type: ignore[no-untyped-call]


@dataclass
class _ChunkTask:
    """A closed chunk: its uncompressed records and message index, waiting to be compressed and written."""

    data: bytes
    start_ns: int
    end_ns: int
    index: dict[int, list[tuple[int, int]]]
    holds_slot: bool


@dataclass
class _MetadataTask:
    name: str
    data: dict[str, str]


class _ChunkedWriter:
    """The MCAP writer behind :class:`McapRecorder`: chunks compressed and written by one worker thread.

    The caller appends messages to the open chunk (cheap: CDR bytes into a buffer); a chunk is closed when it
    reaches ``chunk_size`` bytes or its first message is ``flush_interval_s`` old (the worker closes idle chunks
    too), then compressed (``compression`` "zstd" at ``level``, or "" for none) and written with its message index,
    in order, and pushed to the OS.
    At most ``max_pending`` closed chunks wait; beyond that the caller blocks (a slow disk slows capture, it never
    grows memory without bound). A write error is kept and raised by the caller's next call.
    Schema and channel records go into the chunk that first uses them, so every complete chunk is readable alone.
    """

    def __init__(self, file: BinaryIO, *, chunk_size: int, level: int, flush_interval_s: float,
                 max_pending: int = 4, compression: str = "zstd") -> None:
        self._file = file
        self._chunk_size = chunk_size
        self._flush_interval_s = flush_interval_s
        self._compression = compression
        self._compressor = zstandard.ZstdCompressor(level=level) if compression == "zstd" else None
        self._lock = threading.Lock()
        self._queue: queue.Queue[_ChunkTask | _MetadataTask | None] = queue.Queue()
        self._slots = threading.Semaphore(max_pending)
        self.error: OSError | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self._chunk = RecordBuilder()
        self._chunk_index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_start_ns = 0
        self._chunk_end_ns = 0
        self._chunk_opened_s: float | None = None
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._offset = 0
        self._worker = threading.Thread(target=self._run, name="mcap-writer", daemon=True)

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the header record, and start the worker."""
        rb = RecordBuilder()
        Header(profile=profile, library=library).write(rb)
        self._emit(MCAP_MAGIC + _end(rb))
        self._file.flush()
        self._worker.start()

    # ---- caller side
    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema id; its record goes into the open chunk."""
        with self._lock:
            sid = len(self._schemas) + 1
            schema = Schema(id=sid, name=name, encoding=encoding, data=data)
            self._schemas[sid] = schema
            schema.write(self._chunk)
            return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """A new channel id; its record goes into the open chunk."""
        with self._lock:
            cid = len(self._channels) + 1
            channel = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata={})
            self._channels[cid] = channel
            self._counts[cid] = 0
            channel.write(self._chunk)
            return cid

    def add_message(self, channel_id: int, log_ns: int, data: Buffer | Sequence[Buffer]) -> None:
        """Append one message (its bytes, or its bytes in parts: each part is copied once, into the chunk) to the
        open chunk; close the chunk when it is full or old."""
        parts: Sequence[Buffer] = (data,) if isinstance(data, (bytes, bytearray, memoryview)) else data
        size = sum(memoryview(part).nbytes for part in parts)
        self._raise_if_failed()
        now = time.monotonic()
        with self._lock:
            if self._chunk_opened_s is None:
                self._chunk_opened_s = now
                self._chunk_start_ns = self._chunk_end_ns = log_ns
            self._chunk_start_ns = min(self._chunk_start_ns, log_ns)
            self._chunk_end_ns = max(self._chunk_end_ns, log_ns)
            self._chunk_index.setdefault(channel_id, []).append((log_ns, self._chunk.count))
            # a Message record: opcode, length, channel id, sequence, log time, publish time, data
            self._chunk.write(struct.pack("<BQHIQQ", Opcode.MESSAGE, 22 + size, channel_id, 0, log_ns, log_ns))
            for part in parts:
                self._chunk.write(part)
            self._counts[channel_id] += 1
            self._message_count += 1
            self._start_ns = log_ns if self._start_ns is None else min(self._start_ns, log_ns)
            self._end_ns = max(self._end_ns, log_ns)
            due = self._chunk.count >= self._chunk_size or now - self._chunk_opened_s >= self._flush_interval_s
        if due:
            self.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Queue a metadata record (written after the chunks queued before it)."""
        self._raise_if_failed()
        self._queue.put(_MetadataTask(name, dict(data)))

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and queue it; blocks while ``max_pending`` chunks wait."""
        self._slots.acquire()
        with self._lock:
            task = self._take_chunk(holds_slot=True)
            if task is not None:
                self._queue.put(task)
        if task is None:
            self._slots.release()

    def finish(self) -> None:
        """Write the last chunk, wait for the worker, then the summary section and the footer."""
        with self._lock:
            task = self._take_chunk(holds_slot=False)
            if task is not None:
                self._queue.put(task)
        self._queue.put(None)
        self._worker.join()
        self._raise_if_failed()
        self._write_summary()

    def abandon(self) -> None:
        """Stop the worker without writing a summary (after an error)."""
        self._queue.put(None)
        if self._worker.is_alive():
            self._worker.join()

    def _raise_if_failed(self) -> None:
        if self.error is not None:
            raise self.error

    def _take_chunk(self, holds_slot: bool) -> _ChunkTask | None:
        """The open chunk as a task, and a fresh empty chunk (call with the lock held)."""
        if not self._chunk_index:
            return None
        task = _ChunkTask(_end(self._chunk), self._chunk_start_ns, self._chunk_end_ns, self._chunk_index, holds_slot)
        self._chunk_index = {}
        self._chunk_opened_s = None
        return task

    # ---- worker side
    def _run(self) -> None:
        while True:
            try:
                task = self._queue.get(timeout=self._flush_interval_s / 4)
            except queue.Empty:
                self._close_idle_chunk()
                continue
            if task is None:
                return
            try:
                if self.error is None:
                    self._write_task(task)
            except OSError as exc:
                self.error = exc
            finally:
                if isinstance(task, _ChunkTask) and task.holds_slot:
                    self._slots.release()

    def _close_idle_chunk(self) -> None:
        with self._lock:
            opened = self._chunk_opened_s
            if opened is not None and time.monotonic() - opened >= self._flush_interval_s:
                task = self._take_chunk(holds_slot=False)
                if task is not None:
                    self._queue.put(task)

    def _emit(self, data: bytes) -> None:
        self._file.write(data)
        self._offset += len(data)

    def _write_task(self, task: _ChunkTask | _MetadataTask) -> None:
        rb = RecordBuilder()
        if isinstance(task, _MetadataTask):
            start = self._offset
            Metadata(name=task.name, metadata=task.data).write(rb)
            blob = _end(rb)
            self._emit(blob)
            self._metadata_indexes.append(MetadataIndex(offset=start, length=len(blob), name=task.name))
            self._file.flush()
            return
        compressed = self._compressor.compress(task.data) if self._compressor is not None else task.data
        Chunk(compression=self._compression, data=compressed, message_start_time=task.start_ns, message_end_time=task.end_ns,
              uncompressed_crc=zlib.crc32(task.data), uncompressed_size=len(task.data)).write(rb)
        chunk_start = self._offset
        chunk_blob = _end(rb)
        index_start = chunk_start + len(chunk_blob)
        offsets: dict[int, int] = {}
        for cid, entries in task.index.items():
            offsets[cid] = index_start + rb.count
            MessageIndex(channel_id=cid, records=entries).write(rb)
        index_blob = _end(rb)
        self._emit(chunk_blob)
        self._emit(index_blob)
        self._file.flush()  # to the OS: a killed process keeps every complete chunk
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=task.start_ns, message_end_time=task.end_ns, chunk_start_offset=chunk_start,
            chunk_length=len(chunk_blob), message_index_offsets=offsets, message_index_length=len(index_blob),
            compression=self._compression, compressed_size=len(compressed), uncompressed_size=len(task.data)))

    def _write_summary(self) -> None:
        rb = RecordBuilder()
        DataEnd(data_section_crc=0).write(rb)
        self._emit(_end(rb))
        summary_start = self._offset
        groups: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            if not records:
                return
            begin = rb.count
            for record in records:
                record.write(rb)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=rb.count - begin))

        stats = Statistics(message_count=self._message_count, schema_count=len(self._schemas),
                           channel_count=len(self._channels), attachment_count=0,
                           metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
                           message_start_time=self._start_ns or 0, message_end_time=self._end_ns,
                           channel_message_counts=dict(self._counts))
        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + rb.count
        for offset in groups:
            offset.write(rb)
        summary = _end(rb)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._emit(summary + footer_head + struct.pack("<I", crc) + MCAP_MAGIC)
        self._file.flush()


class McapRecorder:
    """Writes ROS 2 messages to an MCAP file (compressed chunks, flushed at least every ``flush_interval_s``).

    Compression and disk writes run on a worker thread, so the caller pays only for serialisation; a disk error
    (full disk, lost mount) surfaces as a :class:`RecordingError` from the next call, and what was written before it
    stays readable (``follow replay`` reads up to the last complete chunk).

    Args:
        path: output file; refused when it exists unless ``force``.
        metadata: MCAP metadata records written at the start (name → string map).
        flush_interval_s: longest time (wall clock, s) a message waits in an unwritten chunk.
        chunk_size: uncompressed bytes after which a chunk is closed.
        compression_level: zstd level of each chunk.
        compression: chunk compression, ``"zstd"`` or ``"none"`` (see :data:`CHUNK_COMPRESSION` for the choice
            per depth format).
    """

    def __init__(self, path: str | Path, *, force: bool = False, metadata: dict[str, dict[str, str]] | None = None,
                 flush_interval_s: float = 1.0, chunk_size: int = 4 * 1024 * 1024,
                 compression_level: int = DEFAULT_COMPRESSION_LEVEL, compression: str = "zstd") -> None:
        if compression not in ("zstd", "none"):
            raise ConfigError(f"chunk compression {compression!r} is unknown", "use zstd or none")
        self.path = Path(path)
        check_writable(self.path, force)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {_os_error_text(exc)}", "choose a writable -o path") from None
        self._writer = _ChunkedWriter(self._file, chunk_size=chunk_size, level=compression_level,
                                      flush_interval_s=flush_interval_s,
                                      compression="" if compression == "none" else compression)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._closed = False
        self._failed = False
        self.message_count = 0
        with self._guard():
            self._writer.start(profile="ros2", library=f"follow {__version__}")
            for name, data in (metadata or {}).items():
                self._writer.add_metadata(name, data)

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        """Turn a disk error into one RecordingError (raised once; later calls are no-ops)."""
        try:
            yield
        except OSError as exc:
            self._failed = True
            raise RecordingError(f"writing {self.path} failed: {_os_error_text(exc)}",
                                 "free disk space or choose another -o path; what was written before the error "
                                 "is readable (`follow replay` reads up to the last complete chunk)") from None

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
        if self._failed:
            return
        self.write_cdr(topic, typename, rosmsg.serialize(msg, typename), stamp_s)

    def write_cdr(self, topic: str, typename: str, data: Buffer | Sequence[Buffer], stamp_s: float) -> None:
        """Write one message already serialised to CDR (its bytes, or its bytes in parts), logged at ``stamp_s``."""
        if self._failed:
            return
        ns = max(0, round(stamp_s * 1e9))
        with self._guard():
            self._writer.add_message(self._channel(topic, typename), ns, data)
        self.message_count += 1

    def write_depth(self, frame: DepthFrame, depth_topic: str, info_topic: str, depth_format: str = "raw") -> None:
        """Write a depth frame and its camera info at the frame's stamp.

        ``depth_format`` "raw": a ``sensor_msgs/Image`` (16UC1 mm or 32FC1 m) on ``depth_topic``; "rvl": a
        ``sensor_msgs/CompressedImage`` ``"16UC1; compressedDepth rvl"`` (lossless) on ``depth_topic`` +
        ``/compressedDepth``, as image_transport names it (millimetre frames only: float depth is a RecordingError).
        The pixels are copied once, into the chunk.
        """
        if self._failed:
            return
        self.write_cdr(info_topic, rosmsg.CAMERA_INFO, rosmsg.camera_info_cdr(frame.info, frame.stamp_s), frame.stamp_s)
        if depth_format == "raw":
            self.write_cdr(depth_topic, rosmsg.IMAGE, rosmsg.image_cdr_parts(frame), frame.stamp_s)
        elif depth_format == "rvl":
            try:
                parts = rosmsg.compressed_depth_rvl_parts(frame)
            except ValueError as exc:
                raise RecordingError(f"cannot record this camera's depth as rvl: {exc}",
                                     "record with --depth-format raw (camera.depth_format: raw)") from None
            self.write_cdr(compressed_depth_topic(depth_topic), rosmsg.COMPRESSED_IMAGE, parts, frame.stamp_s)
        else:
            raise ConfigError(f"depth format {depth_format!r} is unknown", f"use one of: {', '.join(DEPTH_FORMATS)}")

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
        if self._failed:
            return
        with self._guard():
            self._writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the open chunk now (it reaches the disk as soon as the worker has compressed it)."""
        if self._failed:
            return
        with self._guard():
            self._writer.flush()

    def close(self) -> None:
        """Finish the file (summary, indexes); safe to call twice. After a disk error it only releases the file."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._failed:
                self._writer.abandon()
            else:
                with self._guard():
                    self._writer.finish()
        finally:
            with contextlib.suppress(OSError):  # the buffered tail failed too; the error was raised already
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


# ---------------------------------------------------------------- depth recordings
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


DEPTH_IMAGE_TYPES = (rosmsg.IMAGE, rosmsg.COMPRESSED_IMAGE)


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


def metadata_json(path: str | Path) -> str:
    """Metadata as JSON text (for `--json` outputs)."""
    return json.dumps(read_metadata(path), indent=2)
