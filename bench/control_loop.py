"""Control-loop period at 500 Hz against the fake UR controller, with a CPU-heavy 30 Hz "perception" thread.

Runs the real ur_rtde client through ``follow.robots.rtde`` inside :class:`follow.live.control.ControlLoop`, once in
its own process (the default) and once as a thread of the perception process, and prints median / p99 / max period,
p99 jitter and missed cycles for each. ``python -m bench.control_loop [--quick] [--seconds S]`` (30 s each; quick 5 s).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.live.control import ControlLoop, LoopLog, LoopSpec
from follow.profile import RobotConfig
from follow.robots import open_robot
from tests.fake_ur.harness import FakeUR, offset_planner, pass_envelope

HOST = "127.0.0.20"
PERCEPTION_HZ = 30.0


def perception_work(rng: np.random.Generator, depth: np.ndarray) -> float:
    """One frame of stand-in perception (≈ 15–25 ms here): numpy over a Kinect-sized image plus pure-Python work."""
    noisy = depth + rng.normal(0.0, 0.002, depth.shape)
    valid = noisy[(noisy > 0.5) & (noisy < 1.85)]
    nearest = float(np.partition(valid, 10)[10])
    acc = 0.0
    for i in range(60_000):  # Python glue holds the GIL, as filters and bookkeeping do
        acc += (i % 7) * 1e-9
    return nearest + acc


@dataclass
class Stats:
    name: str
    ended: str
    cycles: int
    median_ms: float
    p99_ms: float
    max_ms: float
    jitter_p99_ms: float
    missed: int
    late: int
    frames: int
    frame_ms: float


def run_case(mode: str, seconds: float, period_s: float) -> Stats:
    """Run the loop in ``mode`` for ``seconds`` with perception beside it."""
    config = RobotConfig(type="rtde", host=HOST, rtde_frequency_hz=1.0 / period_s)
    spec = LoopSpec(robot_factory=functools.partial(open_robot, config),
                    planner_factory=functools.partial(offset_planner, (0.3, -0.2, 0.2, 0.0, 0.1, 0.0), 3.0),
                    envelope_factory=functools.partial(pass_envelope, None))
    loop = ControlLoop(spec, mode="process" if mode == "process" else "thread")
    loop.start()
    stop = threading.Event()
    frames: list[float] = []
    logs: list[LoopLog] = []

    def perception() -> None:
        rng = np.random.default_rng(0)
        depth = rng.uniform(0.4, 2.5, (424, 512))
        next_t = time.perf_counter()
        while not stop.is_set():
            t0 = time.perf_counter()
            perception_work(rng, depth)
            frames.append(time.perf_counter() - t0)
            loop.set_goal(np.eye(4), time.monotonic())
            logs.append(loop.drain())  # the recorder's job, done here as the engine would
            next_t += 1.0 / PERCEPTION_HZ
            time.sleep(max(0.0, next_t - time.perf_counter()))

    th = threading.Thread(target=perception, daemon=True)
    th.start()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end and loop.poll() is None:
        time.sleep(0.05)
    stop.set()
    th.join()
    result = loop.stop()
    logs.append(loop.drain())
    periods = np.concatenate([log.column("period_s") for log in logs])[5:]  # skip start-up (watchdog arming)
    jitter = np.abs(periods - period_s)
    ended = "ran to the end" if result.error is None else f"ended early: {result.error.what}"
    return Stats(name=f"{mode} loop + perception thread", ended=ended, cycles=result.cycles,
                 median_ms=float(np.median(periods) * 1e3), p99_ms=float(np.percentile(periods, 99) * 1e3),
                 max_ms=float(periods.max() * 1e3), jitter_p99_ms=float(np.percentile(jitter, 99) * 1e3),
                 missed=result.missed_cycles, late=int(np.sum(periods > 1.5 * period_s)), frames=len(frames),
                 frame_ms=float(np.median(frames) * 1e3) if frames else 0.0)


def main(argv: list[str] | None = None) -> None:
    """Print the control-loop timing table."""
    ap = argparse.ArgumentParser(prog="python -m bench.control_loop")
    ap.add_argument("--quick", action="store_true", help="5 s per case instead of 30 s")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--modes", nargs="*", default=["process", "thread"])
    args = ap.parse_args(argv if argv is not None else [])
    quick = args.quick or os.environ.get("FOLLOW_BENCH_QUICK") == "1"
    seconds = args.seconds or (5.0 if quick else 30.0)
    period_s = 0.002
    console = Console(width=150)
    results = []
    with FakeUR(HOST):
        for mode in args.modes:
            console.print(f"[bench.control_loop] {mode}: {seconds:g} s at {1 / period_s:g} Hz ...")
            results.append(run_case(mode, seconds, period_s))
    table = Table(title=f"Control loop at {1 / period_s:g} Hz vs the fake UR, perception at {PERCEPTION_HZ:g} Hz "
                        f"({seconds:g} s each, {os.cpu_count()} CPUs)")
    for col in ("case", "cycles", "median ms", "p99 ms", "max ms", "p99 |jitter| ms", "missed cycles",
                "periods > 1.5×", "perception frames", "frame ms (median)"):
        table.add_column(col, justify="right" if col != "case" else "left")
    for s in results:
        table.add_row(s.name, str(s.cycles), f"{s.median_ms:.3f}", f"{s.p99_ms:.3f}", f"{s.max_ms:.3f}",
                      f"{s.jitter_p99_ms:.3f}", str(s.missed), str(s.late), str(s.frames), f"{s.frame_ms:.1f}")
    console.print(table)
    for s in results:
        console.print(f"{s.name}: {s.ended}")
    if len(results) == 2 and results[0].p99_ms > 0:
        console.print(f"thread / process p99 period ratio: {results[1].p99_ms / results[0].p99_ms:.1f}×")


if __name__ == "__main__":
    main(sys.argv[1:])
