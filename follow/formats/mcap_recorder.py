"""Typed ROS 2 recording into MCAP (ros2msg schemas, CDR messages, zstd chunks), and the metadata every recording
and run carries (software version, kind, the resolved profile)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follow import __version__
from follow.errors import ConfigError, RecordingError
from follow.formats import rosmsg
from follow.formats.mcap_writer import DEFAULT_COMPRESSION_LEVEL, Buffer, ChunkedWriter
from follow.formats.preflight import check_writable, os_error_text
from follow.formats.topics import DEPTH_FORMATS, compressed_depth_topic
from follow.frames import DepthFrame, FloatArray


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
            raise RecordingError(f"cannot write {self.path}: {os_error_text(exc)}", "choose a writable -o path") from None
        self._writer = ChunkedWriter(self._file, chunk_size=chunk_size, level=compression_level,
                                      flush_interval_s=flush_interval_s,
                                      compression="" if compression == "none" else compression)
        self._channels: dict[str, int] = {}
        self._channel_metadata: dict[str, dict[str, str]] = {}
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
            raise RecordingError(f"writing {self.path} failed: {os_error_text(exc)}",
                                 "free disk space or choose another -o path; what was written before the error "
                                 "is readable (`follow replay` reads up to the last complete chunk)") from None

    def _channel(self, topic: str, typename: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(typename)
            if sid is None:
                sid = self._writer.register_schema(typename, "ros2msg", rosmsg.msgdef(typename).encode())
                self._schemas[typename] = sid
            cid = self._writer.register_channel(topic, "cdr", sid, self._channel_metadata.get(topic))
            self._channels[topic] = cid
        return cid

    def set_channel_metadata(self, topic: str, metadata: dict[str, str]) -> None:
        """Channel metadata for ``topic`` (e.g. rosbag2's ``offered_qos_profiles``, so that ``ros2 bag play`` latches
        it); takes effect when the topic's first message is written, so call it before."""
        if topic in self._channels:
            raise ValueError(f"{topic} already has its channel: set its metadata before its first message")
        self._channel_metadata[topic] = dict(metadata)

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

    def write_cdr_rows(self, topic: str, typename: str, rows: NDArray[np.uint8], stamps_s: FloatArray) -> None:
        """Write n messages already serialised to CDR, one per row of ``rows`` (n, size), logged at ``stamps_s`` (n,)
        seconds: the same file as n :meth:`write_cdr` calls, in one step."""
        if self._failed or rows.shape[0] == 0:
            return
        ns = np.maximum(0, np.rint(np.asarray(stamps_s, dtype=np.float64) * 1e9)).astype(np.int64)
        with self._guard():
            self._writer.add_messages(self._channel(topic, typename), ns, rows)
        self.message_count += rows.shape[0]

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
        self.write_cdr(topic, rosmsg.POINT_STAMPED, rosmsg.point_cdr(stamp_s, p_m, frame_id), stamp_s)

    def write_pose(self, topic: str, stamp_s: float, T: FloatArray, frame_id: str = "base") -> None:
        """Write a geometry_msgs/PoseStamped from a 4×4 transform (metres)."""
        self.write_cdr(topic, rosmsg.POSE_STAMPED, rosmsg.pose_cdr(stamp_s, T, frame_id), stamp_s)

    def write_joints(self, topic: str, stamp_s: float, q_rad: FloatArray, qd_rad_s: FloatArray | None = None) -> None:
        """Write a sensor_msgs/JointState (rad, rad/s)."""
        self.write_cdr(topic, rosmsg.JOINT_STATE, rosmsg.joint_state_cdr(stamp_s, q_rad, qd_rad_s), stamp_s)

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
