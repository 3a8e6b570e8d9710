"""The MCAP byte writer behind :class:`follow.formats.mcap_recorder.McapRecorder`: chunks compressed and written
by one worker thread, flushed at least every ``flush_interval_s`` so a killed process loses at most that much."""

from __future__ import annotations

import queue
import struct
import threading
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from numpy.typing import NDArray

from follow.errors import ConfigError
from follow.formats.topics import DEPTH_FORMATS, MCAP_MAGIC

DEFAULT_COMPRESSION_LEVEL = 3  # zstd level per chunk; see bench/recording.py for the size / time trade-off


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


# a Message record's fixed part: opcode, record length, channel id, sequence, log time, publish time (31 bytes, packed)
_MESSAGE_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"), ("sequence", "<u4"),
                            ("log_time", "<u8"), ("publish_time", "<u8")])


class ChunkedWriter:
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

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A new channel id; its record (with ``metadata``, e.g. rosbag2's ``offered_qos_profiles``) goes into the
        open chunk."""
        with self._lock:
            cid = len(self._channels) + 1
            channel = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                              metadata=dict(metadata or {}))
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
        with self._lock:
            self._chunk_index.setdefault(channel_id, []).append((log_ns, self._chunk.count))
            # a Message record: opcode, length, channel id, sequence, log time, publish time, data
            self._chunk.write(struct.pack("<BQHIQQ", Opcode.MESSAGE, 22 + size, channel_id, 0, log_ns, log_ns))
            for part in parts:
                self._chunk.write(part)
            due = self._count_added(channel_id, 1, log_ns, log_ns)
        if due:
            self.flush()

    def _count_added(self, channel_id: int, n: int, first_ns: int, last_ns: int) -> bool:
        """Book ``n`` messages of ``channel_id`` just written into the open chunk, logged ``first_ns`` … ``last_ns``
        (the lock held); True when the chunk is now full or old."""
        now = time.monotonic()
        if self._chunk_opened_s is None:
            self._chunk_opened_s = now
            self._chunk_start_ns = self._chunk_end_ns = first_ns
        self._chunk_start_ns = min(self._chunk_start_ns, first_ns)
        self._chunk_end_ns = max(self._chunk_end_ns, last_ns)
        self._counts[channel_id] += n
        self._message_count += n
        self._start_ns = first_ns if self._start_ns is None else min(self._start_ns, first_ns)
        self._end_ns = max(self._end_ns, last_ns)
        return self._chunk.count >= self._chunk_size or now - self._chunk_opened_s >= self._flush_interval_s

    def add_messages(self, channel_id: int, log_ns: NDArray[np.int64], payloads: NDArray[np.uint8]) -> None:
        """Append ``n`` messages of one channel at once: ``log_ns`` (n,) log times (ns), ``payloads`` (n, size) their
        bytes, one row each (messages of equal size: a run's poses and joint states). The records are built in one
        array and copied into the chunk under one lock — the same bytes as ``n`` :meth:`add_message` calls, at a
        small part of their cost (a live run logs three messages every 2 ms control cycle)."""
        n, size = payloads.shape
        if n == 0:
            return
        self._raise_if_failed()
        times = np.ascontiguousarray(log_ns, dtype=np.uint64).reshape(n)
        header = np.zeros(n, dtype=_MESSAGE_HEADER)
        header["opcode"] = Opcode.MESSAGE
        header["length"] = 22 + size
        header["channel_id"] = channel_id
        header["log_time"] = times
        header["publish_time"] = times
        records = np.empty((n, _MESSAGE_HEADER.itemsize + size), dtype=np.uint8)
        records[:, :_MESSAGE_HEADER.itemsize] = header.view(np.uint8).reshape(n, _MESSAGE_HEADER.itemsize)
        records[:, _MESSAGE_HEADER.itemsize:] = payloads
        with self._lock:
            offsets = self._chunk.count + records.shape[1] * np.arange(n)
            self._chunk_index.setdefault(channel_id, []).extend(zip(times.tolist(), offsets.tolist(), strict=True))
            self._chunk.write(records.tobytes())
            due = self._count_added(channel_id, n, int(times.min()), int(times.max()))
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
