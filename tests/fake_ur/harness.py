"""Test helpers around the fake controller: start it in a subprocess, talk to its control port, and small
picklable planner / envelope stand-ins for the control loop."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tests.fake_ur.server import CONTROL_PORT

REPO = Path(__file__).resolve().parents[2]


class FakeUR:
    """A fake controller subprocess on ``host`` (a loopback address of its own: 127.0.0.2, 127.0.0.3, …)."""

    def __init__(self, host: str, *args: str, log_path: Path | None = None) -> None:
        self.host = host
        cmd = [sys.executable, "-m", "tests.fake_ur", "--host", host, *args]
        if log_path is not None:
            cmd += ["--log", str(log_path)]
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": str(REPO)})
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith("READY"):
            self.proc.kill()
            _, err = self.proc.communicate(timeout=5)
            raise RuntimeError(f"fake UR on {host} did not start: {line!r} {err[-2000:]}")

    def request(self, text: str) -> Any:
        """Send one control-channel request and return its JSON reply."""
        with socket.create_connection((self.host, CONTROL_PORT), timeout=5.0) as s:
            f = s.makefile("rw")
            f.write(text + "\n")
            f.flush()
            return json.loads(f.readline())

    def fault(self, kind: str, arg: float = 0.0) -> None:
        """Inject a fault now (see FakeController.inject)."""
        assert self.request(f"fault {kind} {arg}") == {"ok": True}

    def events(self) -> list[dict[str, Any]]:
        """Everything the controller recorded so far."""
        result: list[dict[str, Any]] = self.request("events")
        return result

    def state(self) -> dict[str, Any]:
        result: dict[str, Any] = self.request("state")
        return result

    def commands(self) -> list[str]:
        """Names of the commands received, in order."""
        return [e["name"] for e in self.events() if e["event"] == "command"]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()

    def __enter__(self) -> FakeUR:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_used: set[str] = set()


def free_loopback(first: int = 50, last: int = 250) -> str:
    """A loopback address 127.0.0.X whose UR ports are free (not used before by this process)."""
    for x in range(first, last):
        host = f"127.0.0.{x}"
        if host in _used:
            continue
        try:
            for port in (29999, 30003, 30004, CONTROL_PORT):
                with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
                    probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    probe.bind((host, port))
        except OSError:
            continue
        _used.add(host)
        return host
    raise RuntimeError("no free loopback address for a fake UR controller")


def wait_for(predicate: Any, timeout_s: float = 5.0, poll_s: float = 0.01) -> bool:
    """Poll ``predicate()`` every ``poll_s`` until true or timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())


# ---------------------------------------------------------------- picklable stand-ins for planner and envelope
@dataclass
class Decision:
    q_command_rad: NDArray[np.float64]
    events: list[str] = field(default_factory=list)
    halted: bool = False


class OffsetPlanner:
    """Setpoint = start joints + ``offset_rad`` ramped in over ``ramp_s`` (the goal pose is ignored)."""

    def __init__(self, q0_rad: NDArray[np.float64], offset_rad: NDArray[np.float64], ramp_s: float) -> None:
        self.q0, self.offset, self.ramp_s = q0_rad, offset_rad, ramp_s
        self.t0: float | None = None
        self.goals = 0

    def set_goal(self, T: NDArray[np.float64] | None, t_s: float) -> None:
        self.goals += 1

    def update(self, q_actual_rad: NDArray[np.float64], t_s: float) -> NDArray[np.float64]:
        if self.t0 is None:
            self.t0 = t_s
        return np.asarray(self.q0 + self.offset * min(1.0, (t_s - self.t0) / self.ramp_s))


class PassEnvelope:
    """Passes the setpoint; halts (and reports ``stale_target``) when no goal came for ``stale_s``."""

    def __init__(self, stale_s: float | None = None) -> None:
        self.stale_s = stale_s

    def filter(self, q_set: NDArray[np.float64], t_s: float, last_target_t_s: float | None,
               q_measured: NDArray[np.float64] | None = None, qd_measured: NDArray[np.float64] | None = None) -> Decision:
        if self.stale_s is not None and (last_target_t_s is None or t_s - last_target_t_s > self.stale_s):
            return Decision(q_set, ["stale_target"], True)
        return Decision(q_set)


def offset_planner(offset_rad: tuple[float, ...], ramp_s: float, state: Any) -> OffsetPlanner:
    """Planner factory for LoopSpec (use functools.partial(offset_planner, offset, ramp))."""
    return OffsetPlanner(np.asarray(state.q_rad, float), np.asarray(offset_rad, float), ramp_s)


def pass_envelope(stale_s: float | None, state: Any) -> PassEnvelope:
    """Envelope factory for LoopSpec."""
    return PassEnvelope(stale_s)
