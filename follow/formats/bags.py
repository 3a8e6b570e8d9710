"""Messages of a recording file, whatever its container: an MCAP through follow's streaming reader, a ROS 1
``.bag`` or a ROS 2 bag (folder, ``.db3`` or ``.mcap``) through rosbags. Each yields (topic, type name, log time in
seconds, decoded message)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

from follow.errors import RecordingError
from follow.formats import rosmsg
from follow.formats.mcap_reader import index_mcap, iter_messages

Message = tuple[str, str, float, Any]  # topic, type name, log time (s), decoded message (None: undecodable)


class MessageSource(Protocol):
    """Topics of a bag and a pass over some of its messages."""

    topics: dict[str, str]
    counts: dict[str, int]

    def messages(self, topics: set[str]) -> Iterator[Message]: ...


class McapMessages:
    """An MCAP file through follow's reader (every valid layout; truncated files read up to the last good record)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        index = index_mcap(path)
        self.topics = dict(index.topics)
        self.counts = dict(index.counts)

    def messages(self, topics: set[str]) -> Iterator[Message]:
        """Decoded messages of ``topics`` in file order."""
        yield from iter_messages(self.path, topics)


def _rosbags_error(path: Path, exc: BaseException) -> RecordingError:
    return RecordingError(f"cannot read {path} as a ROS bag ({type(exc).__name__}: {exc})",
                          "check that it is a complete ROS 1 .bag or ROS 2 bag folder")


class RosbagsMessages:
    """A ROS 1 ``.bag`` or a ROS 2 bag (folder with metadata.yaml, or its .db3 / .mcap) through rosbags."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.topics: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        try:
            with self._reader() as reader:
                for conn in reader.connections:
                    self.topics[conn.topic] = conn.msgtype
                    self.counts[conn.topic] = self.counts.get(conn.topic, 0) + int(conn.msgcount)
        except RecordingError:
            raise
        except Exception as exc:
            raise _rosbags_error(path, exc) from None

    def _reader(self) -> Any:
        from rosbags.highlevel import AnyReader

        return AnyReader([self.path], default_typestore=rosmsg.typestore())

    def messages(self, topics: set[str]) -> Iterator[Message]:
        """Decoded messages of ``topics`` in time order; an undecodable one is yielded as None."""
        try:
            with self._reader() as reader:
                conns = [c for c in reader.connections if c.topic in topics]
                for conn, ns, raw in reader.messages(connections=conns):
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception:
                        msg = None
                    yield conn.topic, conn.msgtype, ns * 1e-9, msg
        except Exception as exc:
            raise _rosbags_error(self.path, exc) from None
