"""Benchmark: the synthetic Kinect v2 camera's cost per frame (one core, numpy).

Rows: the full noisy frame (render + noise + millimetre quantisation), its stages, the clean frame, and the
alternative the renderer replaces — ray-casting the moving parts over the whole image instead of their image-space
bounding boxes. Also the wall time of a 600-frame (20 s) stream. Run: ``python -m bench.synthetic``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.cameras.kinect_noise import apply_kinect_noise
from follow.cameras.scenarios import fingertip_m
from follow.cameras.scene import rays, render_depth_m
from follow.cameras.synthetic import open_synthetic, render_frame
from follow.frames import CameraInfo
from follow.profile import CameraConfig

FRAMES = 120


def _time_ms(fn: Callable[[int], object], n: int = FRAMES, warmup: int = 5) -> tuple[float, float]:
    for k in range(warmup):
        fn(k)
    samples = []
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        samples.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(samples)), float(np.percentile(samples, 95))


def main() -> None:
    """Print median / p95 ms per frame of each variant and the ratios against the noisy frame."""
    info = CameraInfo.kinect2_sd()
    cfg = CameraConfig(scenario="lissajous", seed=0)
    clean_cfg = dataclasses.replace(cfg, noise_scale=0.0)
    fps = cfg.fps_hz
    tips = fingertip_m("lissajous", np.arange(FRAMES + 10) / fps)
    sx, sy = rays(info)
    clean_img = render_depth_m(tips[0], info)

    rows: list[tuple[str, tuple[float, float]]] = [
        ("noisy frame (render_frame)", _time_ms(lambda k: render_frame(cfg, k / fps))),
        ("clean frame (noise_scale 0)", _time_ms(lambda k: render_frame(clean_cfg, k / fps))),
        ("  stage: ray cast, bbox-restricted", _time_ms(lambda k: render_depth_m(tips[k], info))),
        ("  stage: Kinect noise", _time_ms(
            lambda k: apply_kinect_noise(clean_img, sx, sy, tips[0], np.random.default_rng(k)))),
        ("alternative: ray cast, whole image", _time_ms(lambda k: render_depth_m(tips[k], info, restrict=False))),
    ]
    base = rows[0][1][0]
    table = Table(title="synthetic Kinect v2 camera, ms per 512×424 frame (one core)")
    table.add_column("variant")
    table.add_column("median ms", justify="right")
    table.add_column("p95 ms", justify="right")
    table.add_column("× noisy frame", justify="right")
    for name, (med, p95) in rows:
        table.add_row(name, f"{med:.2f}", f"{p95:.2f}", f"{med / base:.2f}")
    bbox, full = rows[2][1][0], rows[4][1][0]

    cam = open_synthetic(dataclasses.replace(cfg, duration_s=20.0))
    t0 = time.perf_counter()
    n = sum(1 for _ in cam.frames())
    stream_s = time.perf_counter() - t0

    console = Console()
    console.print(table)
    console.print(f"bbox restriction speeds the ray cast up {full / bbox:.1f}× over the whole-image cast")
    console.print(f"{n}-frame stream (20 s at {fps:g} Hz): {stream_s:.2f} s wall, {stream_s / n * 1e3:.2f} ms/frame")


if __name__ == "__main__":
    main()
