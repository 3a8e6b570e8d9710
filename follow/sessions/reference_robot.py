"""`follow record --reference-robot rtde://HOST`: the reference robot's TCP pose, logged into the recording.

The thesis' test protocol: the robot runs a program from its pendant while the camera watches it; the robot's own
TCP path is the reference the engine's run is scored against (``follow evaluate REC.mcap RUN.mcap`` reads it from
:data:`follow.formats.topics.REFERENCE_POSE_TOPIC`). Only the RTDE *receive* interface is used — nothing is uploaded to
the controller, so the pendant program keeps running.

A sampling thread reads the controller's ``timestamp`` and ``actual_TCP_pose`` at ``frequency_hz``; the poses are
written into the recording by the recording thread (one writer per file) at every frame, stamped in the recording's
clock: controller time → host time through the smallest observed ``host − controller`` offset (the package that
arrived fastest), host time → recording clock through the largest observed ``frame stamp − host arrival time``
(the frame delivered fastest), estimated over the first frames before any pose is written. Poses stamped before
the first frame are not written.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

from follow.errors import DeviceError
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.topics import REFERENCE_POSE_TOPIC
from follow.frames import DepthFrame
from follow.profile import RobotConfig

log = logging.getLogger(__name__)

VARIABLES = ["timestamp", "actual_TCP_pose", "actual_q"]
DEFAULT_FREQUENCY_HZ = 125.0  # every UR streams at 125 Hz (CB3's rate); plenty against a 30 Hz camera
BASE_FRAME = "base"
SETTLE_FRAMES = 5  # poses wait for this many frames: the first frame, written while everything warms up, is late


class ReferenceRobot:
    """The reference robot's TCP, sampled over RTDE and written into a recording (a ``follow.sessions.record`` hook).

    Args:
        config: the robot section (``host``: ``rtde://HOST`` or ``HOST``; ``rtde_connect_timeout_s``,
            ``rtde_data_timeout_s``).
        frequency_hz: RTDE output frequency and sampling rate (Hz).
        receive: an already-connected ``RTDEReceiveInterface`` (else one is opened).
    """

    def __init__(self, config: RobotConfig, frequency_hz: float | None = None, receive: Any = None) -> None:
        from follow.robots.rtde import RTDE_PORT, _map_error, _probe, parse_host

        self.host = parse_host(config.host)
        self.config = config
        self.frequency_hz = float(frequency_hz or config.rtde_frequency_hz or DEFAULT_FREQUENCY_HZ)
        if receive is None:
            _probe(self.host, RTDE_PORT, config.rtde_connect_timeout_s)
            try:
                import rtde_receive
            except ImportError as exc:  # pragma: no cover - a dependency
                raise DeviceError("ur_rtde is not installed", "pip install ur-rtde") from exc
            try:
                receive = rtde_receive.RTDEReceiveInterface(self.host, self.frequency_hz, VARIABLES)
            except RuntimeError as exc:
                raise _map_error(self.host, exc, "starting the receive interface for the reference") from exc
        self._recv = receive
        self._samples: deque[tuple[float, float, list[float]]] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._error: DeviceError | None = None
        self._ctrl_to_host_s: float | None = None
        self._host_to_rec_s: float | None = None
        self._first_stamp_s: float | None = None
        self._closed = False
        self.written = 0
        self.frames = 0
        self.sampled = 0
        self._thread = threading.Thread(target=self._sample, name="follow-reference-robot", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ sampling thread
    def _sample(self) -> None:
        r = self._recv
        period_s = 1.0 / self.frequency_hz
        last_ts: float | None = None
        last_fresh = time.monotonic()
        while not self._stop.is_set():
            try:
                ts = float(r.getTimestamp())
                now = time.monotonic()
                if ts != last_ts and ts > 0.0:
                    pose = list(r.getActualTCPPose())
                    with self._lock:
                        self._samples.append((ts, now, pose))
                        self.sampled += 1
                    last_ts, last_fresh = ts, now
                elif not r.isConnected():
                    self._fail(f"lost the RTDE connection to the reference robot at {self.host}")
                    return
                elif now - last_fresh > max(self.config.rtde_data_timeout_s, 0.5):
                    self._fail(f"no RTDE data from the reference robot at {self.host} for {now - last_fresh:.1f} s")
                    return
            except RuntimeError as exc:
                self._fail(f"reading the reference robot at {self.host} failed: {' '.join(str(exc).split())}")
                return
            time.sleep(period_s)

    def _fail(self, what: str) -> None:
        self._error = DeviceError(what, "check the cable and the controller, then record again; the recording up "
                                        "to now is kept")

    # ------------------------------------------------------------------ the record hook
    def on_frame(self, recorder: McapRecorder, frame: DepthFrame) -> None:
        """Called by ``follow.sessions.record`` after each frame was written: write the poses sampled so far.

        Raises:
            DeviceError: the reference robot stopped streaming (the recording ends; what was written is kept).
        """
        now = time.monotonic()
        offset = frame.stamp_s - now
        self._host_to_rec_s = offset if self._host_to_rec_s is None else max(self._host_to_rec_s, offset)
        if self._first_stamp_s is None:
            self._first_stamp_s = frame.stamp_s
        self.frames += 1
        if self.frames >= SETTLE_FRAMES:
            self._write(recorder)
        if self._error is not None:
            raise self._error

    def finish(self, recorder: McapRecorder) -> None:
        """Called by ``follow.sessions.record`` before the file is finished: write the last poses, stop sampling and
        disconnect. Never raises (it runs in ``finally``)."""
        try:
            if self._host_to_rec_s is not None:
                self._write(recorder)
            recorder.add_metadata("follow.reference_robot", {
                "host": self.host, "topic": REFERENCE_POSE_TOPIC, "poses": str(self.written),
                "frequency_hz": f"{self.frequency_hz:g}",
                "controller_to_host_s": f"{self._ctrl_to_host_s or 0.0:.6f}",
                "host_to_recording_s": f"{self._host_to_rec_s or 0.0:.6f}",
                "error": self._error.one_line() if self._error is not None else ""})
        except Exception:  # the recording itself failed: its own error is raised by record()
            log.debug("writing the reference poses failed", exc_info=True)
        finally:
            self.close()

    def _write(self, recorder: McapRecorder) -> None:
        with self._lock:
            batch = list(self._samples)
            self._samples.clear()
        if not batch:
            return
        delays = [t_host - ts for ts, t_host, _ in batch]
        low = min(delays)
        self._ctrl_to_host_s = low if self._ctrl_to_host_s is None else min(self._ctrl_to_host_s, low)
        assert self._host_to_rec_s is not None and self._first_stamp_s is not None
        from follow.robots.rtde import pose_to_matrix

        for ts, _, pose in batch:
            stamp_s = ts + self._ctrl_to_host_s + self._host_to_rec_s
            if stamp_s < self._first_stamp_s:
                continue
            recorder.write_pose(REFERENCE_POSE_TOPIC, stamp_s, pose_to_matrix(pose), BASE_FRAME)
            self.written += 1

    def close(self) -> None:
        """Stop sampling and disconnect (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join(2.0)
        from follow.robots.rtde import _disconnect_quietly, _retire

        _disconnect_quietly(self._recv)
        _retire(self._recv)

    def __enter__(self) -> ReferenceRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_reference_robot(host: str, config: RobotConfig | None = None) -> ReferenceRobot:
    """Connect to the reference robot at ``host`` (``rtde://HOST`` or ``HOST``) with ``config``'s RTDE settings."""
    import dataclasses

    base = config if config is not None else RobotConfig()
    return ReferenceRobot(dataclasses.replace(base, type="rtde", host=host))

