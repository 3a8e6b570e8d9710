"""Real hands: what the target does on a person's hand, an empty room and real frames, ``robust`` against ``hands``.

Per five-finger scenario (follow/cameras/scenarios.py, Kinect v2 noise, every frame of the scenario's default
length) and profile: the frames with a hand in view that got a target (coverage), the targets in frames with no hand
(the body, the head, the chair), the target's jumps (second differences > 50 mm between consecutive frames, both
with a target), the targets more than 25 mm from every true fingertip (on the palm, the body), and the perception
time per frame (ms median on one core, measured in the same loop). Then the real SR305 frames (tests/data): the
fingertip search time on 640×480 frames.

``python -m bench hands`` (FOLLOW_BENCH_QUICK=1: every 3rd frame).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.cameras.scenarios import get_scenario
from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo, DepthFrame
from follow.perception import make_pipeline
from follow.profile import load_profile

SCENES = ("open-hand-wave", "enter-leave", "point-rotate", "point-still", "furniture")
PROFILES = ("robust", "hands")
FPS = 30.0
JUMP_M = 0.05
OFF_TIP_M = 0.025
SR305 = CameraInfo(640, 480, 476.007, 476.007, 313.683, 242.755, frame_id="sr305_depth_optical")
SR305_DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "sr305_hands"


def _one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def scene_row(scene: str, profile: str, step: int) -> dict[str, float]:
    """The figures of one scenario through one profile (see the module)."""
    prof = load_profile(profile, [f"camera.scenario={scene}"])
    sc = get_scenario(scene)
    pipe = None
    pts, shown, ms, off = [], [], [], 0
    for k in range(0, int(sc.default_duration_s * FPS), step):
        t = k / FPS
        frame = render_frame(prof.camera, t)
        pipe = pipe or make_pipeline(prof.perception, frame.info)
        t0 = time.perf_counter()
        det = pipe.process(frame)
        ms.append((time.perf_counter() - t0) * 1e3)
        visible = bool(sc.hand_visible(t)[0])
        shown.append(visible)
        pts.append(det.point_m)
        if det.point_m is not None and visible:
            off += bool(np.nanmin(np.linalg.norm(sc.all_fingertips_m(t)[0] - det.point_m, axis=1)) > OFF_TIP_M)
    seen = np.array(shown)
    has = np.array([p is not None for p in pts])
    p = np.array([q if q is not None else [np.nan] * 3 for q in pts])
    second = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) if step == 1 else np.zeros(0)
    return {"in_view": int(seen.sum()), "coverage": float(has[seen].mean()) if seen.any() else float("nan"),
            "no_hand": int((~seen).sum()), "false": int((has & ~seen).sum()),
            "jumps": int(np.count_nonzero(second > JUMP_M)), "judged": int(np.count_nonzero(np.isfinite(second))),
            "off_tip": off, "ms": float(np.median(ms))}


def sr305_ms(profile: str, repeats: int = 5) -> float | None:
    """Median perception time (ms) of ``profile`` over the real SR305 frames, each ``repeats`` times."""
    from PIL import Image

    paths = sorted(SR305_DATA.glob("*/*.png"))
    if not paths:
        return None
    sets = ["perception.crop.min_depth_m=0.2", "perception.crop.max_depth_m=1.5", "perception.tracking.acquire_s=0"]
    pipe = make_pipeline(load_profile(profile, sets).perception, SR305)
    ms = []
    for path in paths:
        with Image.open(path) as image:
            depth = np.asarray(image).astype(np.uint16)
        for k in range(repeats):
            pipe.reset()
            t0 = time.perf_counter()
            pipe.process(DepthFrame(k / FPS, depth, 0.000125, SR305))
            ms.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ms))


def main() -> None:
    """Print the real-hands table."""
    _one_core()
    step = 3 if os.environ.get("FOLLOW_BENCH_QUICK") == "1" else 1
    table = Table(title="Real hands: the target on five-finger scenes (Kinect v2 noise), one core")
    for col in ("scene", "profile", "in-view frames", "with a target %", "no-hand frames", "targets without a hand",
                "jumps > 50 mm", f"targets > {OFF_TIP_M * 1e3:.0f} mm off a fingertip", "perception ms"):
        table.add_column(col, justify="right")
    for scene in SCENES:
        for profile in PROFILES:
            r = scene_row(scene, profile, step)
            cov = f"{100 * r['coverage']:.1f}" if r["in_view"] else "—"
            jumps = f"{r['jumps']} of {r['judged']}" if step == 1 else "—"
            table.add_row(scene, profile, str(r["in_view"]), cov, str(r["no_hand"]), str(r["false"]), jumps,
                          str(r["off_tip"]), f"{r['ms']:.2f}")
    Console(width=170).print(table)
    robust_ms, hands_ms = sr305_ms("robust"), sr305_ms("hands")
    if robust_ms is not None and hands_ms is not None:
        print(f"real SR305 frames (640×480, tests/data/sr305_hands), perception ms median: robust {robust_ms:.2f}, "
              f"hands {hands_ms:.2f} (hands / robust {hands_ms / robust_ms:.1f}×)")


if __name__ == "__main__":
    main()
