"""The live loop (`follow follow`) at 500 Hz with the robust profile's perception at 30 Hz.

Runs :func:`follow.live.session.run_live` — capture thread, perception and run logging in this process, the control loop in
its own process — on the real-time simulator and on the real ur_rtde client against the fake UR controller, and,
for comparison, with the loop as a thread of this process. Prints median / p99 / max control period, p99 |jitter|,
missed and late cycles, the camera rate, perception and capture → goal latency, and how fast the stop went out after
the session ended (a requested stop) or after a protective stop injected into the fake controller (a fault), and
the CPU time the hypervisor stole from this VM meanwhile (late cycles on a shared VM coincide with it), and each
process's CPU share (cores kept busy on average): the control loop's process (the robot client's threads included),
this process (capture, perception, run logging), the synthetic camera's render process and the fake controller —
with the frames perception kept out of
those the camera delivered (the loop must leave perception the camera's rate on 2 cores; target: the loop ≤ 0.3 of a
core at 500 Hz).

The loop's own share is set apart from its robot client's in the same run: a last loop process drives the fake
controller through ur_rtde for as long with stand-ins that compute nothing (hold the start joints), so its CPU share
is what ur_rtde's threads and calls and the 500 Hz sleep cost on this machine; the difference to the loop process
above is the planner and envelope's.

The floor of the machine is measured in the same run: ``cyclictest`` (rt-tests, C, SCHED_FIFO 99, memory locked,
CPU latency 0 µs) wakes every 2 ms alongside each case and counts its own wake-ups later than one period — cycles
no loop on this machine could have kept — and a last row runs it alone on the idle machine. (``apt-get install
rt-tests``; the columns read "—" without it.)
``python -m bench.live [--quick] [--seconds S]`` (30 s per case; quick 5 s).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table

from follow.errors import FollowError
from follow.live.session import LiveSummary, run_live, summary_of
from follow.profile import load_profile
from tests.fake_ur.harness import FakeUR, offset_planner, pass_envelope

HOSTS = ("127.0.0.21", "127.0.0.22", "127.0.0.23")


@dataclass
class Case:
    name: str
    robot: str
    mode: str
    fault: str | None = None


@dataclass
class Floor:
    """What cyclictest saw: wake-ups, those later than one period, the worst latency (ms)."""

    wakeups: int
    late: int
    max_ms: float


class CyclicTest:
    """``cyclictest`` running beside a case: one thread, SCHED_FIFO 99, 2 ms interval, histogram in µs."""

    HISTOGRAM_US = 100_000

    def __init__(self, period_s: float = 0.002) -> None:
        self.period_us = round(period_s * 1e6)
        exe = shutil.which("cyclictest")
        self.proc = None if exe is None else subprocess.Popen(
            [exe, "-m", "-p", "99", "-i", str(self.period_us), "-q", "-h", str(self.HISTOGRAM_US)],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    def finish(self) -> Floor | None:
        """Stop it and parse its histogram (None when cyclictest is not installed or failed)."""
        if self.proc is None:
            return None
        self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return None
        return parse_cyclictest(out, self.period_us)


def parse_cyclictest(text: str, period_us: int) -> Floor | None:
    """Histogram lines ``<µs> <count>`` and the ``# Total`` / ``# Max Latencies`` / ``# Histogram Overflows`` lines
    of a one-thread ``cyclictest -q -h N`` → :class:`Floor` (late: wake-ups more than ``period_us`` µs late)."""
    late, total, max_us = 0, 0, None
    for line in text.splitlines():
        parts = line.split()
        if line.startswith("# Total:") and len(parts) >= 3:
            total = int(parts[2])
        elif line.startswith("# Max Latencies:") and len(parts) >= 4:
            max_us = int(parts[3])
        elif line.startswith("# Histogram Overflows:") and len(parts) >= 4:
            late += int(parts[3])  # later than the whole histogram: late too
        elif len(parts) == 2 and parts[0].isdigit() and parts[1].isdigit() and int(parts[0]) > period_us:
            late += int(parts[1])
    return None if max_us is None else Floor(total, late, max_us / 1e3)


@dataclass
class Row:
    case: Case
    summary: LiveSummary
    ended: str
    steal_ms: float
    floor: Floor | None = None
    fake_cpu_share: float | None = None


def process_cpu_s(pid: int) -> float:
    """User + system CPU time (s) of process ``pid`` so far (Linux /proc; 0 elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def steal_ms() -> float:
    """CPU time the hypervisor took from this VM so far (all CPUs, /proc/stat ``steal``), ms; 0 off Linux."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return float(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def run_case(case: Case, seconds: float, host: str) -> Row:
    """One live session of ``seconds`` (a fault case ends at its fault)."""
    overrides = ["camera.scenario=lissajous", f"camera.duration_s={seconds + 5:g}", "robot.rtde_data_timeout_s=0.1"]
    if case.robot == "rtde":
        overrides += ["robot.type=rtde", f"robot.host={host}"]
    profile = load_profile("robust", overrides)
    fake = FakeUR(host, *(["--faults", case.fault] if case.fault else [])) if case.robot == "rtde" else None
    steal0 = steal_ms()
    cyclic = CyclicTest()
    fake_cpu0, wall0 = (process_cpu_s(fake.proc.pid) if fake else 0.0), time.monotonic()
    fake_share: float | None = None
    try:
        summary = run_live(profile, None, duration_s=seconds, loop_mode=case.mode)
        ended = summary.stopped_by
    except FollowError as exc:
        found = summary_of(exc)
        summary = found if found is not None else LiveSummary(output=Path(""))
        ended = f"ended by the fault: {exc.what}"
    finally:
        floor = cyclic.finish()
        if fake is not None:
            fake_share = (process_cpu_s(fake.proc.pid) - fake_cpu0) / max(1e-9, time.monotonic() - wall0)
            fake.close()
    return Row(case, summary, ended, steal_ms() - steal0, floor, fake_share)


def client_floor_share(seconds: float, host: str) -> float:
    """The CPU share (cores) of a loop process that drives the fake controller through ur_rtde for ``seconds`` with
    stand-ins that compute nothing: ur_rtde's threads and calls plus the 500 Hz sleep, without our planner and
    envelope."""
    import functools

    from follow.live.control import ControlLoop, LoopSpec
    from follow.live.loop import open_live_robot

    profile = load_profile("robust", ["robot.type=rtde", f"robot.host={host}", "robot.rtde_data_timeout_s=0.1"])
    spec = LoopSpec(robot_factory=functools.partial(open_live_robot, profile.robot),
                    planner_factory=functools.partial(offset_planner, (0.0,) * 6, 1.0),
                    envelope_factory=functools.partial(pass_envelope, None), max_s=seconds)
    with FakeUR(host):
        loop = ControlLoop(spec)
        loop.start()
        while loop.poll() is None:
            time.sleep(0.05)
            loop.drain()
        result = loop.stop()
    result.raise_for_error()
    return result.cpu_share


def main(argv: list[str] | None = None) -> None:
    """Print the live-loop timing table."""
    ap = argparse.ArgumentParser(prog="python -m bench.live")
    ap.add_argument("--quick", action="store_true", help="5 s per case instead of 30 s")
    ap.add_argument("--seconds", type=float, default=None)
    args = ap.parse_args(argv if argv is not None else [])
    quick = args.quick or os.environ.get("FOLLOW_BENCH_QUICK") == "1"
    seconds = args.seconds or (5.0 if quick else 30.0)
    console = Console(width=240)
    cases = [Case("sim, loop process", "sim", "process"),
             Case("fake UR (ur_rtde), loop process", "rtde", "process"),
             Case("fake UR (ur_rtde), loop thread", "rtde", "thread"),
             Case("fake UR, protective stop at 2 s", "rtde", "process", "protective_stop@2")]
    rows: list[Row] = []
    for case, host in zip(cases, (*HOSTS, HOSTS[0]), strict=True):
        console.print(f"[bench.live] {case.name}: {seconds:g} s ...")
        t0 = time.monotonic()
        rows.append(run_case(case, seconds, host))
        console.print(f"[bench.live]   done in {time.monotonic() - t0:.1f} s: {rows[-1].ended}")
    table = Table(title=f"`follow follow` (robust, synthetic camera 30 Hz) — control loop at 500 Hz, {seconds:g} s "
                        f"per case, {os.cpu_count()} CPUs")
    for col in ("case", "cycles", "median ms", "p99 ms", "max ms", "p99 |jitter| ms", "missed", "late > 1.5×",
                "fps", "frames kept", "CPU loop / engine / camera / fake", "perception ms (p99)", "capture→goal ms (p99)",
                "stop after ms", "VM steal ms",
                "floor: cyclictest late > 2 ms (max ms)"):
        table.add_column(col, justify="left" if col == "case" else "right")
    for r in rows:
        s = r.summary
        perception = s.stage_stats.get("perception")
        latency = s.stage_stats.get("latency")
        table.add_row(r.case.name, str(s.cycles), f"{s.period_median_ms:.3f}", f"{s.period_p99_ms:.3f}",
                      f"{s.period_max_ms:.3f}", f"{s.jitter_p99_ms:.3f}", str(s.missed_cycles), str(s.late_cycles),
                      f"{s.camera_fps_hz:.1f}", f"{s.frames}/{s.frames + s.dropped_frames}",
                      f"{s.loop_cpu_share:.2f} / {s.engine_cpu_share:.2f} / {s.camera_cpu_share:.2f} / "
                      + (f"{r.fake_cpu_share:.2f}" if r.fake_cpu_share is not None else "—"),
                      f"{perception.p99_ms:.2f}" if perception else "—",
                      f"{latency.p99_ms:.2f}" if latency else "—",
                      f"{s.stop_latency_ms:.3f}" if s.stop_latency_ms is not None else "—", f"{r.steal_ms:.0f}",
                      _floor_text(r.floor))
    console.print("[bench.live] the robot client's floor: a loop process with stand-ins, ur_rtde, fake UR ...")
    client_floor = client_floor_share(seconds, HOSTS[1])
    console.print("[bench.live] cyclictest alone on the idle machine ...")
    idle = CyclicTest()
    time.sleep(seconds)
    idle_floor = idle.finish()
    table.add_row("machine floor: cyclictest alone, idle", str(idle_floor.wakeups if idle_floor else "—"),
                  *("",) * 13, _floor_text(idle_floor))
    console.print(table)
    for r in rows:
        s = r.summary
        console.print(f"{r.case.name}: {r.ended}; {s.cycles} cycles, p99 period {s.period_p99_ms:.3f} ms, max "
                      f"{s.period_max_ms:.2f} ms, p99 |jitter| {s.jitter_p99_ms:.3f} ms, missed {s.missed_cycles}, "
                      f"late {s.late_cycles}, stop after {s.stop_latency_ms or 0.0:.3f} ms; CPU loop "
                      f"{s.loop_cpu_share:.2f} / engine {s.engine_cpu_share:.2f} / camera {s.camera_cpu_share:.2f} / fake "
                      + (f"{r.fake_cpu_share:.2f}" if r.fake_cpu_share is not None else "—")
                      + f" of a core; frames kept {s.frames}/{s.frames + s.dropped_frames}; floor (cyclictest late > one "
                      f"period, max ms): {_floor_text(r.floor)}", soft_wrap=True)
    console.print(f"machine floor, cyclictest alone on the idle machine: {_floor_text(idle_floor)}", soft_wrap=True)
    by = {r.case.name: r.summary for r in rows}
    proc, thread = by.get(cases[1].name), by.get(cases[2].name)
    if proc is not None:
        console.print(f"the loop's process with ur_rtde: {proc.loop_cpu_share:.2f} of a core; the robot client's floor "
                      f"in the same run (stand-ins computing nothing): {client_floor:.2f}; planner + envelope: "
                      f"{proc.loop_cpu_share - client_floor:.2f}", soft_wrap=True)
    if proc is not None and thread is not None and proc.jitter_p99_ms > 0:
        console.print(f"thread / process p99 |jitter| ratio: {thread.jitter_p99_ms / proc.jitter_p99_ms:.1f}×")


def _floor_text(floor: Floor | None) -> str:
    return "—" if floor is None else f"{floor.late} ({floor.max_ms:.2f})"


if __name__ == "__main__":
    main(sys.argv[1:])
