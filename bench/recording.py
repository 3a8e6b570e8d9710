"""Benchmark: recording a 30 Hz Kinect v2-size depth stream to MCAP — ms per frame and bytes per frame.

Rows: follow's recorder (zstd chunks compressed on a worker thread) at several zstd levels, and the alternatives it
replaces measured in the same run: mcap's stock ``Writer`` (compresses each chunk in the caller, zstd default
level), lz4 chunks, and no compression. For each: the caller's cost per ``write_depth`` (median / p95 ms: what the
capture loop pays), the process CPU per frame (all threads: what the machine pays), and the file size per frame.
Frames are synthetic (thesis-xyz, rendered before timing) and handed over at 30 Hz. The last line is the
information floor of this noise: the entropy of the noisy millimetres given the clean scene, which no lossless coder can beat.
Run: ``python -m bench.recording``.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from rich.console import Console
from rich.table import Table

from follow import rosmsg
from follow.cameras.scenarios import get_scenario
from follow.cameras.scene import render_depth_m
from follow.cameras.synthetic import render_frame
from follow.frames import DepthFrame
from follow.profile import CameraConfig
from follow.recording import DEFAULT_COMPRESSION_LEVEL, McapRecorder

FRAMES = 90  # 3 s at 30 Hz
RATE_HZ = 30.0  # frames are handed over at the camera's rate, as a live capture loop does
DEPTH, INFO = "/kinect2/sd/image_depth_rect", "/kinect2/sd/camera_info"

Result = tuple[float, float, float, float]  # caller median ms, caller p95 ms, CPU ms per frame, bytes per frame


def _frames() -> list[DepthFrame]:
    cam = CameraConfig(scenario="thesis-xyz")
    return [render_frame(cam, k / cam.fps_hz) for k in range(FRAMES)]


def _measure(write: Callable[[DepthFrame], None], close: Callable[[], None], path: Path,
             frames: list[DepthFrame]) -> Result:
    samples = []
    cpu0 = time.process_time()
    start = time.perf_counter()
    for k, frame in enumerate(frames):
        wait = start + k / RATE_HZ - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        t0 = time.perf_counter()
        write(frame)
        samples.append((time.perf_counter() - t0) * 1e3)
    close()
    cpu_ms = (time.process_time() - cpu0) * 1e3 / len(frames)
    return (float(np.median(samples)), float(np.percentile(samples, 95)), cpu_ms, path.stat().st_size / len(frames))


def _follow(frames: list[DepthFrame], path: Path, level: int) -> Result:
    rec = McapRecorder(path, force=True, compression_level=level)
    return _measure(lambda f: rec.write_depth(f, DEPTH, INFO), rec.close, path, frames)


def _stock(frames: list[DepthFrame], path: Path, compression: CompressionType) -> Result:
    f = open(path, "wb")  # noqa: SIM115 - closed by finish below
    w = Writer(f, chunk_size=4 * 1024 * 1024, compression=compression)
    w.start(profile="ros2", library="bench")
    ids = {}
    for topic, typename in ((INFO, rosmsg.CAMERA_INFO), (DEPTH, rosmsg.IMAGE)):
        sid = w.register_schema(typename, "ros2msg", rosmsg.msgdef(typename).encode())
        ids[topic] = w.register_channel(topic, "cdr", sid)

    def write(frame: DepthFrame) -> None:
        ns = round(frame.stamp_s * 1e9)
        info = rosmsg.camera_info_msg(frame.info, frame.stamp_s)
        w.add_message(ids[INFO], ns, rosmsg.serialize(info, rosmsg.CAMERA_INFO), ns)
        w.add_message(ids[DEPTH], ns, rosmsg.serialize(rosmsg.image_msg(frame), rosmsg.IMAGE), ns)

    def close() -> None:
        w.finish()  # type: ignore[no-untyped-call]
        f.close()

    return _measure(write, close, path, frames)


def entropy_floor_bytes(frame: DepthFrame) -> float:
    """Bytes of the frame's noisy millimetres given the clean scene (order-0 entropy of the residual)."""
    tip = get_scenario("thesis-xyz").tip_m(frame.stamp_s)[0]
    clean = np.rint(render_depth_m(tip, frame.info) * 1000.0).astype(np.int64)
    noisy = frame.depth.astype(np.int64)
    residual = np.where((noisy > 0) & (clean > 0), noisy - clean, 1 << 20)  # dropouts as one extra symbol
    _, counts = np.unique(residual, return_counts=True)
    p = counts / counts.sum()
    return float(-(p * np.log2(p)).sum() * residual.size / 8)


def main() -> None:
    """Print the per-frame costs and sizes of each writer variant."""
    frames = _frames()
    rows: list[tuple[str, Result]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for level in sorted({1, 2, DEFAULT_COMPRESSION_LEVEL, 5}):
            tag = " (default)" if level == DEFAULT_COMPRESSION_LEVEL else ""
            rows.append((f"follow, zstd level {level}{tag}", _follow(frames, d / f"f{level}.mcap", level)))
        rows.append(("alternative: mcap Writer, zstd (in caller)", _stock(frames, d / "s.mcap", CompressionType.ZSTD)))
        rows.append(("alternative: mcap Writer, lz4", _stock(frames, d / "l.mcap", CompressionType.LZ4)))
        rows.append(("alternative: mcap Writer, none", _stock(frames, d / "n.mcap", CompressionType.NONE)))
    stock_cpu = rows[-3][1][2]
    table = Table(title=f"recording {FRAMES} synthetic 512×424 depth frames (thesis-xyz) to MCAP")
    for col in ("variant", "caller median ms", "caller p95 ms", "CPU ms/frame", "× stock CPU", "KB/frame"):
        table.add_column(col, justify="left" if col == "variant" else "right")
    for name, (med, p95, cpu, size) in rows:
        table.add_row(name, f"{med:.2f}", f"{p95:.2f}", f"{cpu:.2f}", f"{cpu / stock_cpu:.2f}", f"{size / 1000:.1f}")
    console = Console()
    console.print(table)
    floor = np.mean([entropy_floor_bytes(f) for f in frames[::30]])
    console.print(f"lossless floor of this noise (entropy given the clean scene): {floor / 1000:.1f} KB/frame; "
                  f"raw 16UC1: {frames[0].depth.nbytes / 1000:.1f} KB/frame")


if __name__ == "__main__":
    main()
