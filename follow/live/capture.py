"""The capture side of a live session: a capture thread hands the newest frame to the engine through a one-frame
slot (:class:`LatestFrame`); the synthetic camera is a device of its own
(:class:`follow.live.synthetic_device.SyntheticDevice`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import NamedTuple, Protocol

from follow.frames import DepthFrame


class Captured(NamedTuple):
    """A frame in the :class:`LatestFrame` slot (a named tuple: ``frame, t_host_s = slot.take(…)`` works).

    Attributes:
        frame: the camera's frame (its ``stamp_s`` in the camera's clock).
        t_host_s: when the capture thread received it, host monotonic s.
    """

    frame: DepthFrame
    t_host_s: float


class Admission(Protocol):
    """A pacer that releases recorded frames at their own clock (:class:`follow.sessions.record.RealtimePacer`)."""

    def admit(self, stamp_s: float) -> bool:
        """Sleep until the frame stamped ``stamp_s`` (s) is due; False when it is too late and is to be dropped."""
        ...


class LatestFrame:
    """A one-frame slot between the capture thread and the engine: the newest frame wins; overwritten frames are
    counted. The capture thread ends it (``finish``), with the exception that ended the stream if any."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Captured | None = None
        self.overwritten = 0
        self.captured = 0
        self.ended = False
        self.error: BaseException | None = None

    def put(self, frame: DepthFrame, t_host_s: float) -> None:
        """Offer a frame captured at host monotonic ``t_host_s``."""
        with self._cond:
            if self._item is not None:
                self.overwritten += 1
            self._item = Captured(frame, t_host_s)
            self.captured += 1
            self._cond.notify()

    def finish(self, error: BaseException | None = None) -> None:
        """The stream ended (``error``: why, when it failed)."""
        with self._cond:
            self.ended, self.error = True, error
            self._cond.notify()

    def take(self, timeout_s: float) -> Captured | None:
        """The newest frame and its capture time, or None after ``timeout_s`` (or when the stream ended)."""
        with self._cond:
            if self._item is None and not self.ended:
                self._cond.wait(timeout_s)
            item, self._item = self._item, None
            return item


def capture_frames(frames: Iterator[DepthFrame], slot: LatestFrame, stop: threading.Event,
                   pacer: Admission | None, keep: Callable[[DepthFrame], None] | None = None) -> None:
    """The capture thread: frames into the slot, paced at their stamps by ``pacer`` for a recording (a
    :class:`follow.sessions.record.RealtimePacer`; devices, the synthetic one too, deliver at their own rate); each frame
    handed to the engine then goes to ``keep`` (the run file's depth topics) — a failure there ends the stream."""
    error: BaseException | None = None
    admit = pacer.admit if pacer is not None else None
    try:
        for frame in frames:
            if stop.is_set():
                break
            if admit is not None and not admit(frame.stamp_s):
                continue
            slot.put(frame, time.monotonic())
            if keep is not None:
                keep(frame)
    except BaseException as exc:  # handed to the engine, which stops the robot and raises it
        error = exc
    finally:
        slot.finish(error)
