"""Benchmark: recording a 30 Hz Kinect v2-size depth stream to MCAP — ms per frame and bytes per frame.

Rows: follow's recorder (chunks compressed on a worker thread) storing raw ``sensor_msgs/Image`` depth at several
zstd levels, and storing lossless RVL ``CompressedImage`` depth (``--depth-format rvl``) with zstd 1 chunks (the
choice) and uncompressed chunks; then the alternatives measured in the same run: 16-bit PNG ``CompressedImage``
(Pillow, in the caller) and mcap's stock ``Writer`` with rosbags serialisation (compresses each chunk in the
caller: zstd default level, lz4, none). For each: the caller's cost per frame (median / p95 ms: what the capture
loop pays), the process CPU per frame (all threads: what the machine pays), and the file size per frame.
Frames are synthetic (thesis-xyz, rendered before timing) and handed over at 30 Hz. The last lines are the
information floor of this noise (the entropy of the noisy millimetres given the clean scene, which no lossless
coder can beat) and issue 6's targets (≤ 2 ms CPU and ≤ 150 KB a frame).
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

from follow.cameras.scenarios import get_scenario
from follow.cameras.scene import render_depth_m
from follow.cameras.synthetic import render_frame
from follow.formats import depth_codecs, rosmsg
from follow.formats.color_images import write_color
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.mcap_writer import DEFAULT_COMPRESSION_LEVEL, chunk_compression_for
from follow.formats.topics import compressed_depth_topic
from follow.frames import DepthFrame
from follow.profile import CameraConfig

FRAMES = 90  # 3 s at 30 Hz
TARGET_CPU_MS, TARGET_KB = 2.0, 150.0  # issue 6: per frame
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


def _follow(frames: list[DepthFrame], path: Path, level: int, depth_format: str = "raw",
            compression: str = "zstd") -> Result:
    rec = McapRecorder(path, force=True, compression=compression, compression_level=level)
    return _measure(lambda f: rec.write_depth(f, DEPTH, INFO, depth_format), rec.close, path, frames)


def _png16(depth_mm: np.ndarray, compress_level: int) -> bytes:
    """A 16-bit grey PNG of ``depth_mm`` (Pillow)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(depth_mm).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def _png(frames: list[DepthFrame], path: Path, compress_level: int) -> Result:
    """follow's recorder (uncompressed chunks) with 16-bit PNG CompressedImage depth encoded by Pillow."""
    rec = McapRecorder(path, force=True, compression="none")

    def write(frame: DepthFrame) -> None:
        rec.write_cdr(INFO, rosmsg.CAMERA_INFO, rosmsg.camera_info_cdr(frame.info, frame.stamp_s), frame.stamp_s)
        png = _png16(frame.depth, compress_level)
        rec.write_cdr(DEPTH + "/compressed", rosmsg.COMPRESSED_IMAGE, rosmsg.compressed_image_cdr_parts(
            frame.stamp_s, frame.info.frame_id, "16UC1; png compressed", png), frame.stamp_s)

    return _measure(write, rec.close, path, frames)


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


def _check_rvl_lossless(frames: list[DepthFrame]) -> None:
    """The RVL rows are only worth timing if RVL gives the frames back bit for bit."""
    for frame in frames[::15]:
        payload = depth_codecs.compressed_depth_rvl(frame.depth)
        back, _ = depth_codecs.decode_compressed_depth(depth_codecs.RVL_FORMAT_16UC1, payload, rosmsg.png16_pixels)
        assert np.array_equal(back, frame.depth), "RVL round trip differs"


def _kernel_ms(frames: list[DepthFrame]) -> tuple[float, float]:
    """Median ms to RVL-encode (into the CompressedImage payload) and to decode one frame, back to back."""
    enc, dec = [], []
    for frame in frames[:30]:
        t0 = time.perf_counter()
        payload = depth_codecs.compressed_depth_rvl(frame.depth)
        t1 = time.perf_counter()
        depth_codecs.decode_compressed_depth(depth_codecs.RVL_FORMAT_16UC1, payload, rosmsg.png16_pixels)
        t2 = time.perf_counter()
        enc.append((t1 - t0) * 1e3)
        dec.append((t2 - t1) * 1e3)
    return float(np.median(enc)), float(np.median(dec))


COLOR_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "rgbd" / "open3d_testdata" / "RGBD" / "color"


def _real_bgrx() -> list[np.ndarray]:
    """Real colour frames (Redwood RGB-D test data, 640×480), centre-cropped to the Kinect v2's 512×424, as BGRX."""
    from PIL import Image

    out = []
    for path in sorted(COLOR_DIR.glob("*.jpg")):
        rgb = np.asarray(Image.open(path).convert("RGB"))
        y0, x0 = (rgb.shape[0] - 424) // 2, (rgb.shape[1] - 512) // 2
        crop = rgb[y0:y0 + 424, x0:x0 + 512]
        out.append(np.concatenate([crop[:, :, ::-1], np.zeros((424, 512, 1), np.uint8)], axis=-1))
    return out


def _color(frames: list[DepthFrame], colors: list[np.ndarray], path: Path, color_format: str) -> Result:
    """rvl depth plus the registered colour (``camera.color_format``), as ``follow record --color`` writes them."""
    rvl_compression, rvl_level = chunk_compression_for("rvl")
    rec = McapRecorder(path, force=True, compression=rvl_compression, compression_level=rvl_level)

    def write(frame: DepthFrame) -> None:
        rec.write_depth(frame, DEPTH, INFO, "rvl")
        write_color(rec, DEPTH, colors[frame.index % len(colors)], frame.stamp_s, frame.info.frame_id, color_format)

    return _measure(write, rec.close, path, frames)


def main() -> None:
    """Print the per-frame costs and sizes of each writer variant."""
    frames = _frames()
    depth_codecs.warm_up()  # JIT (or cache load) outside every timing
    _check_rvl_lossless(frames)
    rvl_compression, rvl_level = chunk_compression_for("rvl")
    rows: list[tuple[str, Result]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for level in sorted({1, 2, DEFAULT_COMPRESSION_LEVEL, 5}):
            tag = " (default)" if level == DEFAULT_COMPRESSION_LEVEL else ""
            rows.append((f"follow raw Image, zstd {level}{tag}", _follow(frames, d / f"f{level}.mcap", level)))
        rows.append((f"follow rvl, {rvl_compression} {rvl_level} (--depth-format rvl)",
                     _follow(frames, d / "rvl.mcap", rvl_level, "rvl", rvl_compression)))
        rows.append(("follow rvl, no chunk compression", _follow(frames, d / "rvl0.mcap", 0, "rvl", "none")))
        rows.append(("alternative: 16-bit PNG (Pillow, level 1)", _png(frames, d / "p1.mcap", 1)))
        rows.append(("alternative: 16-bit PNG (Pillow, level 6)", _png(frames, d / "p6.mcap", 6)))
        rows.append(("alternative: mcap Writer, zstd (in caller)", _stock(frames, d / "s.mcap", CompressionType.ZSTD)))
        rows.append(("alternative: mcap Writer, lz4", _stock(frames, d / "l.mcap", CompressionType.LZ4)))
        rows.append(("alternative: mcap Writer, none", _stock(frames, d / "n.mcap", CompressionType.NONE)))
    stock_cpu, stock_size = rows[-3][1][2], rows[-3][1][3]
    table = Table(title=f"recording {FRAMES} synthetic 512×424 depth frames (thesis-xyz) to MCAP at {RATE_HZ:.0f} Hz")
    for col in ("variant", "caller median ms", "caller p95 ms", "CPU ms/frame", "× stock CPU", "KB/frame",
                "× stock size", "targets"):
        table.add_column(col, justify="left" if col == "variant" else "right")
    for name, (med, p95, cpu, size) in rows:
        meets = "yes" if cpu <= TARGET_CPU_MS and size / 1000 <= TARGET_KB else "no"
        table.add_row(name, f"{med:.2f}", f"{p95:.2f}", f"{cpu:.2f}", f"{cpu / stock_cpu:.2f}", f"{size / 1000:.1f}",
                      f"{size / stock_size:.2f}", meets)
    console = Console(width=150)
    console.print(table)
    floor = np.mean([entropy_floor_bytes(f) for f in frames[::30]])
    console.print(f"lossless floor of this noise (entropy given the clean scene): {floor / 1000:.1f} KB/frame; "
                  f"raw 16UC1: {frames[0].depth.nbytes / 1000:.1f} KB/frame")
    enc_ms, dec_ms = _kernel_ms(frames)
    console.print(f"RVL on one core, frames back to back: encode {enc_ms:.2f} ms, decode {dec_ms:.2f} ms a frame (median)")
    console.print(f"targets (issue 6): ≤ {TARGET_CPU_MS:.1f} ms CPU and ≤ {TARGET_KB:.0f} KB per frame; "
                  f"\"× stock\" is against mcap's Writer with zstd; rvl topic: {compressed_depth_topic(DEPTH)}")
    colors = _real_bgrx()
    if not colors:
        console.print(f"registered colour: skipped (no colour frames in {COLOR_DIR})")
        return
    color_table = Table(title=f"rvl depth + registered colour (--color), {len(colors)} real 512×424 colour frames "
                              "(Redwood) cycled, 30 Hz")
    depth_only = dict(rows)[f"follow rvl, {rvl_compression} {rvl_level} (--depth-format rvl)"]
    for col in ("colour", "caller median ms", "CPU ms/frame", "KB/frame", "colour's CPU ms", "colour's KB"):
        color_table.add_column(col, justify="left" if col == "colour" else "right")
    with tempfile.TemporaryDirectory() as tmp:
        for fmt, label in (("raw", "raw bgra8 Image"), ("jpeg", "jpeg q90 CompressedImage")):
            med, _, cpu, size = _color(frames, colors, Path(tmp) / f"c_{fmt}.mcap", fmt)
            color_table.add_row(label, f"{med:.2f}", f"{cpu:.2f}", f"{size / 1000:.1f}", f"{cpu - depth_only[2]:.2f}",
                                f"{(size - depth_only[3]) / 1000:.1f}")
    console.print(color_table)
    console.print("colour's share = the row minus the rvl depth-only row above (same frames, same run); five real "
                  "images cycled: zstd finds repeats a live stream would not have, so raw colour is smaller here")


if __name__ == "__main__":
    main()
