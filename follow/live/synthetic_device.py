"""The synthetic camera as a live device: its frames are rendered in a process of their own.

Rendering a frame costs ≈ 9 ms of CPU (ray casting and the Kinect noise model, :mod:`follow.cameras.synthetic`). In
the engine's process that work would hold its interpreter lock beside perception and the run's logging; a real
camera's driver costs the engine nothing of the kind. So the frames are rendered where a device would render them:
in a child process that renders frame k when it is due (``k / fps_hz`` s after the start) and skips, counted in
:attr:`SyntheticDevice.dropped`, the frames whose time passed while it was late — the stream stays in step with the
wall clock however slow the machine, as a real camera's does. Frame k is byte for byte
``render_frame(config, k / fps_hz)`` (``tests/unit/test_synthetic_device.py``).

The child is started when the device is made, and it loads its numba kernels then, so no start-up cost lands in the
session; frames cross a pipe (≈ 0.4 MB each at 30 fps) and each is copied once into the engine's process.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from follow.cameras.synthetic import DEPTH_UNIT_M
from follow.errors import DeviceError
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig

READY_TIMEOUT_S = 60.0  # a fresh clone's first start may compile the numba kernels of the renderer
POLL_S = 0.05  # how often the reader looks at the stop request while it waits for a frame


def _stopped(conn: Any, wait_s: float) -> bool:
    """Wait up to ``wait_s`` (s) for the session's stop (any message on the pipe, or the pipe closed)."""
    if not conn.poll(max(0.0, wait_s)):
        return False
    with contextlib.suppress(EOFError, OSError):
        conn.recv()
    return True


def _render_worker(config: CameraConfig, conn: Any) -> None:
    """The child: warm up, say ready, wait for the start (first index, origin on the shared monotonic clock), then
    render each frame when due and send its header (index, frames skipped so far, CPU time s, true tip, meta) and
    its pixels; ``("end", dropped, cpu_s)`` when the stream is over, ``("error", text)`` if rendering failed."""
    try:
        from follow.cameras.synthetic import frame_count, render_frame

        render_frame(config, 0.0)
        conn.send(("ready",))
        message = conn.recv()
        if message[0] != "start":
            return
        first_index, origin_s = int(message[1]), float(message[2])
        period_s = 1.0 / config.fps_hz
        n = frame_count(config)
        k, dropped = first_index, 0
        while k < n and not _stopped(conn, 0.0):
            due_k = int((time.perf_counter() - origin_s) / period_s)
            if due_k > k:  # late: the frames in between are gone, as on a device
                dropped += min(due_k, n) - k
                k = due_k
                if k >= n:
                    break
            wait_s = origin_s + k * period_s - time.perf_counter()
            if wait_s > 0 and _stopped(conn, wait_s):
                break
            frame = render_frame(config, k * period_s)
            tip = () if frame.true_tip_m is None else tuple(float(v) for v in frame.true_tip_m)
            conn.send(("frame", k, dropped, time.process_time(), tip, frame.meta))
            conn.send_bytes(np.ascontiguousarray(frame.depth).tobytes())
            k += 1
        conn.send(("end", dropped, time.process_time()))
    except (BrokenPipeError, EOFError, OSError):
        pass  # the session went away
    except Exception as exc:
        with contextlib.suppress(BrokenPipeError, OSError):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class SyntheticDevice:
    """The synthetic camera's live stream, rendered in a child process (see the module docstring).

    Make it early (the child warms up meanwhile), iterate :meth:`frames` once, :meth:`close` it at the end.
    """

    def __init__(self, config: CameraConfig, start_method: str = "spawn") -> None:
        self.config = config
        self.info = CameraInfo.kinect2_sd()
        self.dropped = 0
        self.cpu_s = 0.0  # the render process' CPU time (s) when it sent its latest frame
        self._first_cpu: tuple[float, float] | None = None  # (its CPU s, host monotonic s) at the first frame
        self._latest_cpu: tuple[float, float] | None = None
        ctx: Any = mp.get_context(start_method)
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._process = ctx.Process(target=_render_worker, args=(config, child_conn),
                                    name="follow-synthetic-camera", daemon=True)
        self._process.start()
        child_conn.close()
        self._ready = False

    def _receive(self) -> Any:
        try:
            return self._conn.recv()
        except (EOFError, OSError):
            raise DeviceError(f"the synthetic camera's render process ended unexpectedly "
                              f"(exit code {self._process.exitcode})", "run again; report it if it repeats") from None

    def wait_ready(self) -> None:
        """Block until the render process is warm (at most ``READY_TIMEOUT_S``); a DeviceError if it is not."""
        if self._ready:
            return
        if not self._conn.poll(READY_TIMEOUT_S):
            raise DeviceError(f"the synthetic camera's render process did not start within {READY_TIMEOUT_S:g} s",
                              "the machine is overloaded: run again when it is less busy")
        message = self._receive()
        if message[0] == "error":
            raise DeviceError(f"the synthetic camera failed: {message[1]}", "check the camera.* keys of the profile")
        self._ready = True

    def frames(self, first_index: int, stop: Any) -> Iterator[DepthFrame]:
        """Frames ``first_index`` … the scenario's last, paced in wall time from now; ends early when ``stop`` (an
        Event) is set."""
        self.wait_ready()
        period_s = 1.0 / self.config.fps_hz
        self._conn.send(("start", first_index, time.perf_counter() - first_index * period_s))
        shape = (self.info.height, self.info.width)
        while not stop.is_set():
            if not self._conn.poll(POLL_S):
                continue
            message = self._receive()
            if message[0] == "end":
                self.dropped, self.cpu_s = int(message[1]), float(message[2])
                return
            if message[0] == "error":
                raise DeviceError(f"the synthetic camera failed: {message[1]}", "check the camera.* keys of the profile")
            _, k, dropped, self.cpu_s, tip, meta = message
            now = time.monotonic()
            if self._first_cpu is None:
                self._first_cpu = (self.cpu_s, now)
            self._latest_cpu = (self.cpu_s, now)
            depth = np.empty(shape, dtype=np.uint16)
            try:
                self._conn.recv_bytes_into(depth.data.cast("B"))
            except (EOFError, OSError):
                raise DeviceError("the synthetic camera's render process ended in the middle of a frame",
                                  "run again; report it if it repeats") from None
            self.dropped = int(dropped)
            yield DepthFrame(stamp_s=k * period_s, depth=depth, depth_unit_m=DEPTH_UNIT_M, info=self.info,
                             true_tip_m=np.asarray(tip, dtype=np.float64) if tip else None, index=int(k),
                             meta=dict(meta))

    @property
    def cpu_share(self) -> float:
        """The cores the render process kept busy between the first and the latest frame it delivered (0 before
        two frames)."""
        if self._first_cpu is None or self._latest_cpu is None or self._latest_cpu[1] <= self._first_cpu[1]:
            return 0.0
        return (self._latest_cpu[0] - self._first_cpu[0]) / (self._latest_cpu[1] - self._first_cpu[1])

    def close(self) -> None:
        """Stop the child and wait for it (at most 2 s, then it is terminated); safe to call twice."""
        if not self._conn.closed:
            with contextlib.suppress(OSError):
                self._conn.send(("stop",))
            self._conn.close()
        self._process.join(2.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(1.0)
