"""Perception benchmark: the fast organized robust fingertip, the exact (PCL-rules) VG + SOR chain, open3d's equivalent
chain, scipy's cKDTree SOR and (when installed) real PCL, on whole and cropped synthetic Kinect v2 frames, one core.

Per chain: per-stage and total ms (median, p95) and the fingertip error against the synthetic ground truth (mm);
ratios are between chains measured in this run. PCL is timed by ``pclbench`` (../shared/tools/pcl-oracle) on the same
cropped and whole clouds when it is on PATH.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.cameras.kinect_noise import apply_kinect_noise
from follow.cameras.scene import (
    FINGER_AXIS,
    FINGER_LENGTH_M,
    FINGER_RADIUS_M,
    Capsule,
    _frame,
    composite_min_m,
    moving_primitives,
    rays,
    static_depth_m,
)
from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo, DepthFrame, FloatArray, depth_to_points
from follow.perception import make_pipeline
from follow.perception.cloud import raw_nearest, take_rows
from follow.perception.outliers import sor_threshold, statistical_outlier_mask
from follow.perception.voxel import voxel_grid
from follow.profile import CameraConfig, load_profile
from follow.sessions.threads import thread_map

SCENARIOS = ("thesis-xyz", "lissajous", "steps", "still")
TIMES_S = (1.0, 3.5, 6.0)
REPEATS = 3
LEAF_M, SOR_K, SOR_STD = 0.01, 25, 1.0
SOR_THREADS = 2  # the second figure of the exact chain: SOR on both cores of the bench machine
CROP_M = (0.5, 1.85)
Stat = dict[str, list[float]]


def _one_core() -> None:
    """Pin this process (and open3d's OpenMP) to one CPU, so every chain runs on one core."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def _frames() -> list[DepthFrame]:
    return [render_frame(CameraConfig(scenario=s, seed=3), t) for s in SCENARIOS for t in TIMES_S]  # type: ignore[arg-type]


def _err_mm(p: np.ndarray | None, frame: DepthFrame) -> float:
    if p is None or frame.true_tip_m is None:
        return float("nan")
    return float(np.linalg.norm(np.asarray(p) - frame.true_tip_m) * 1000.0)


def _record(stats: Stat, stages: dict[str, float]) -> None:
    for k, v in stages.items():
        stats.setdefault(k, []).append(v)
    stats.setdefault("total", []).append(sum(stages.values()))


def _pipeline_chain(profile: str, overrides: list[str]) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    cfg = load_profile(profile, overrides).perception
    info = render_frame(CameraConfig(), 0.0).info
    pipe = make_pipeline(cfg, info, time.perf_counter)

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        det = pipe.process(frame)
        return dict(det.stage_ms), det.point_m

    return run


def _cloud(frame: DepthFrame, crop: bool) -> np.ndarray:
    pts = depth_to_points(frame.depth_m(), frame.info).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not crop:
        return pts
    z = pts[:, 2]
    return pts[(z >= np.float32(CROP_M[0])) & (z <= np.float32(CROP_M[1]))]  # numpy's way, as crop_depth keeps them


def _open3d_chain(crop: bool) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    import open3d as o3d

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        t0 = time.perf_counter()
        pts = _cloud(frame, crop)
        cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))  # type: ignore[call-overload]
        t1 = time.perf_counter()
        vox = cloud.voxel_down_sample(LEAF_M).point.positions.numpy()
        t2 = time.perf_counter()
        legacy = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vox.astype(np.float64)))
        _, kept = legacy.remove_statistical_outlier(nb_neighbors=SOR_K + 1, std_ratio=SOR_STD)
        t3 = time.perf_counter()
        p = raw_nearest(vox[np.asarray(kept)].astype(np.float32))
        t4 = time.perf_counter()
        return {"cloud": (t1 - t0) * 1e3, "voxel": (t2 - t1) * 1e3, "sor": (t3 - t2) * 1e3,
                "nearest": (t4 - t3) * 1e3}, p

    return run


def _ckdtree_sor(crop: bool) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    from scipy.spatial import cKDTree

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        vox = voxel_grid(_cloud(frame, crop), LEAF_M)
        t0 = time.perf_counter()
        d, _ = cKDTree(vox).query(vox, SOR_K + 1, workers=1)
        mean = (d[:, 1:].sum(axis=1) / SOR_K).astype(np.float32)
        keep = mean <= sor_threshold(mean, np.ones(len(mean), bool), SOR_STD)
        t1 = time.perf_counter()
        return {"sor": (t1 - t0) * 1e3}, raw_nearest(vox[keep])

    return run


def _numpy_cloud(crop: bool) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    """The front end before the one-pass kernel: organized cloud in numpy, finite points, then the crop."""
    key = "crop" if crop else "cloud"

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        t0 = time.perf_counter()
        _cloud(frame, crop)
        return {key: (time.perf_counter() - t0) * 1e3}, None

    return run


def _open3d_cloud(crop: bool) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    """open3d's depth → cloud (``create_from_depth_image``, its ``depth_max`` as the far crop), then the near crop."""
    import open3d as o3d

    info = render_frame(CameraConfig(), 0.0).info
    K = o3d.core.Tensor([[info.fx, 0.0, info.cx], [0.0, info.fy, info.cy], [0.0, 0.0, 1.0]], o3d.core.float64)
    key = "crop" if crop else "cloud"

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        t0 = time.perf_counter()
        image = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(frame.depth)))
        cloud = o3d.t.geometry.PointCloud.create_from_depth_image(
            image, K, depth_scale=1.0 / frame.depth_unit_m, depth_max=CROP_M[1] if crop else 100.0)
        pts = cloud.point.positions.numpy()
        if crop:
            pts = pts[pts[:, 2] >= CROP_M[0]]
        return {key: (time.perf_counter() - t0) * 1e3}, None

    return run


def _exact_stages(crop: bool, threads: int = 1) -> Callable[[DepthFrame], tuple[dict[str, float], Any]]:
    """The exact VG + SOR stages; ``threads`` > 1 runs the SOR search on that many threads, on every CPU of this
    process for the call (the rest of the bench stays on one core)."""
    parallel = thread_map(threads)

    def run(frame: DepthFrame) -> tuple[dict[str, float], Any]:
        pts = _cloud(frame, crop)
        t0 = time.perf_counter()
        vox = voxel_grid(pts, LEAF_M)
        t1 = time.perf_counter()
        with _cores(threads):
            kept = take_rows(vox, statistical_outlier_mask(vox, SOR_K, SOR_STD, parallel=parallel))
        t2 = time.perf_counter()
        return {"voxel": (t1 - t0) * 1e3, "sor": (t2 - t1) * 1e3}, raw_nearest(kept)

    return run


@contextlib.contextmanager
def _cores(threads: int) -> Iterator[None]:
    """With threads > 1, this thread (and the helper threads it starts) may use every CPU meanwhile."""
    if threads == 1 or not hasattr(os, "sched_setaffinity"):
        yield
        return
    pinned = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    try:
        yield
    finally:
        os.sched_setaffinity(0, pinned)


def _measure(chain: Callable[[DepthFrame], tuple[dict[str, float], Any]], frames: list[DepthFrame],
             repeats: int) -> tuple[Stat, list[float]]:
    chain(frames[0])  # warm-up (numba cache load, open3d init)
    stats: Stat = {}
    errors: list[float] = []
    for frame in frames:
        for r in range(repeats):
            stages, p = chain(frame)
            _record(stats, stages)
            if r == 0:
                errors.append(_err_mm(p, frame))
    return stats, errors


def _pcl(frames: list[DepthFrame], crop: bool) -> dict[str, float] | None:
    exe = shutil.which("pclbench")
    if exe is None:
        return None
    vg, sor = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i, frame in enumerate(frames[:: max(1, len(frames) // 4)]):
            path = Path(tmp) / f"f{i}.xyz"
            _cloud(frame, crop).astype("<f4").tofile(path)
            out = subprocess.run([exe, str(path), "5", str(LEAF_M), str(SOR_K), str(SOR_STD)], capture_output=True,
                                 text=True, check=True).stdout
            words = out.split("median ms:")[1].split()
            vg.append(float(words[words.index("vg") + 1]))
            sor.append(float(words[words.index("sor") + 1]))
    return {"voxel": float(np.median(vg)), "sor": float(np.median(sor)), "total": float(np.median(vg) + np.median(sor))}


def _fmt(values: list[float] | None) -> str:
    if not values:
        return ""
    return f"{np.median(values):.2f} / {np.percentile(values, 95):.2f}"



# ---------------------------------------------------------------- fingertip hops (perception.tracking)
# Two sequences through the robust profile, tracking off and on:
# - SR305 hands (tests/data/sr305_hands, 19 real frames of an open hand 0.47-0.61 m away, 20 camera frames
#   apart): each real frame played HOP_REPEATS times with fresh sensor noise (independent depth noise 1 mm at 0.5 m
#   growing with z^2, 2 % dropout), a still hand over one second; jumps counted within each real frame's replays.
# - a synthetic open hand: the scene's person with the index finger and three more extended fingers 35-68 mm
#   beside it, tips within 1 mm of its range, Kinect v2 noise, the hand 0.55-0.65 m away moving slowly.

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "sr305_hands"
SR305 = CameraInfo(640, 480, 476.007, 476.007, 313.683, 242.755, frame_id="sr305_depth_optical")
SR305_UNIT_M = 0.000125
SR305_CROP = ["perception.crop.min_depth_m=0.2", "perception.crop.max_depth_m=1.5"]
HOP_REPEATS = 30
HOP_M = 0.06
#: the extra fingers of the synthetic open hand: sideways offset from the index finger (m), tip set back (m)
EXTRA_FINGERS = ((0.035, 0.0005), (0.068, 0.001), (-0.05, 0.0))


def sr305_frames() -> list[Path]:
    """The SR305 frames, in sequence order (vendored in tests/data; empty when absent)."""
    if not DATA.is_dir():
        return []
    return sorted(DATA.glob("*/*.png"), key=lambda p: (p.parent.name, int(p.stem)))


def load_sr305(path: Path) -> np.ndarray:
    """One SR305 depth frame (480×640 uint16, 0.125 mm units)."""
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image).astype(np.uint16)


def noisy_sr305(depth: np.ndarray, rng: np.random.Generator, stamp_s: float) -> DepthFrame:
    """``depth`` with fresh independent noise: σ = 1 mm · (z / 0.5 m)², 2 % of the valid pixels dropped."""
    z = depth.astype(np.float64) * SR305_UNIT_M
    valid = depth > 0
    z = z + rng.normal(size=z.shape) * 0.001 * (z / 0.5) ** 2
    raw = np.where(valid & (rng.random(z.shape) >= 0.02), np.rint(z / SR305_UNIT_M), 0)
    return DepthFrame(stamp_s, np.clip(raw, 0, 65534).astype(np.uint16), SR305_UNIT_M, SR305)


def open_hand_tip(t_s: float) -> FloatArray:
    """The index fingertip of the synthetic open hand at ``t_s`` (m): a slow loop 0.55–0.65 m from the camera."""
    w = 2 * math.pi / 20.0
    return np.array([0.05 * math.sin(w * t_s), 0.02 + 0.03 * math.sin(2 * w * t_s), 0.60 + 0.05 * math.cos(w * t_s)])


def open_hand_depth_m(tip_m: FloatArray, info: CameraInfo) -> np.ndarray:
    """Clean depth (m) of the synthetic scene with an open hand: the index finger and ``EXTRA_FINGERS``."""
    fwd = np.array(FINGER_AXIS)
    side, _, _ = _frame(fwd)
    prims = list(moving_primitives(tip_m))
    for offset_m, back_m in EXTRA_FINGERS:
        tip = np.asarray(tip_m) + offset_m * side - back_m * fwd
        end = tip - FINGER_RADIUS_M * fwd
        knuckle = end - FINGER_LENGTH_M * fwd
        prims.append(Capsule(tuple(knuckle), tuple(end), FINGER_RADIUS_M))
    depth = static_depth_m(info).copy()
    composite_min_m(depth, prims, info, True)
    return depth


def open_hand_frames(n: int = 300, fps_hz: float = 30.0, seed: int = 5) -> Iterator[DepthFrame]:
    """``n`` noisy Kinect v2 frames of the open hand (uint16 mm)."""
    info = CameraInfo.kinect2_sd()
    sx, sy = rays(info)
    for k in range(n):
        t = k / fps_hz
        tip = open_hand_tip(t)
        rng = np.random.default_rng(np.random.SeedSequence([seed, k]))
        depth_m, _ = apply_kinect_noise(open_hand_depth_m(tip, info), sx, sy, tip, rng)
        yield DepthFrame(t, np.rint(depth_m * 1000.0).astype(np.uint16), 0.001, info, true_tip_m=tip, index=k)


def jumps_mm(points: list[FloatArray | None]) -> np.ndarray:
    """Frame-to-frame target jumps (mm) between consecutive frames that both have a target."""
    out = [float(np.linalg.norm(b - a)) * 1e3 for a, b in itertools.pairwise(points)
           if a is not None and b is not None]
    return np.array(out)


def summary(j_mm: np.ndarray) -> dict[str, float]:
    """Median / p95 jump (mm), jumps above ``HOP_M``, and how many jumps were measured."""
    if len(j_mm) == 0:
        return {"median_mm": math.nan, "p95_mm": math.nan, "hops": 0, "n": 0}
    return {"median_mm": float(np.median(j_mm)), "p95_mm": float(np.percentile(j_mm, 95)),
            "hops": int(np.count_nonzero(j_mm > HOP_M * 1e3)), "n": len(j_mm)}


def sr305_jumps(tracking: bool, overrides: list[str] | None = None, repeats: int = HOP_REPEATS) -> np.ndarray:
    """Jumps (mm) over the noisy SR305 replays (see the module), tracking on or off."""
    sets = [*SR305_CROP, f"perception.tracking.enabled={str(tracking).lower()}", *(overrides or [])]
    pipe = make_pipeline(load_profile("robust", sets).perception, SR305)
    rng = np.random.default_rng(16)
    out = []
    for path in sr305_frames():
        depth = load_sr305(path)
        pipe.reset()
        pts = [pipe.process(noisy_sr305(depth, rng, k / 30.0)).point_m for k in range(repeats)]
        out.append(jumps_mm(pts))
    return np.concatenate(out) if out else np.zeros(0)


def open_hand_run(tracking: bool, overrides: list[str] | None = None, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Jumps (mm) and per-frame error to the index fingertip (mm) over the synthetic open hand."""
    sets = [f"perception.tracking.enabled={str(tracking).lower()}", *(overrides or [])]
    info = CameraInfo.kinect2_sd()
    pipe = make_pipeline(load_profile("robust", sets).perception, info)
    pts, err = [], []
    for frame in open_hand_frames(n):
        p = pipe.process(frame).point_m
        pts.append(p)
        assert frame.true_tip_m is not None
        err.append(float(np.linalg.norm(p - frame.true_tip_m)) * 1e3 if p is not None else math.nan)
    return jumps_mm(pts), np.array(err)



def hops_table(console: Console) -> None:
    """Print the fingertip hop table (tracking off / on)."""
    table = Table(title=f"Target jumps frame to frame (robust profile), hops = jumps > {HOP_M * 1e3:.0f} mm")
    for col in ("sequence", "tracking", "jumps", "median mm", "p95 mm", "> 20 mm", "hops"):
        table.add_column(col, justify="right")
    for tracking in (False, True):
        rows = []
        if sr305_frames():
            rows.append((f"SR305 hands, each ×{HOP_REPEATS} noisy", sr305_jumps(tracking)))
        rows.append(("synthetic open hand (4 fingers)", open_hand_run(tracking)[0]))
        for name, j in rows:
            s = summary(j)
            table.add_row(name, "on" if tracking else "off", str(s["n"]), f"{s['median_mm']:.1f}",
                          f"{s['p95_mm']:.1f}", str(int(np.count_nonzero(j > 20.0))), str(s["hops"]))
    console.print(table)


def _pcl_frame(frame: DepthFrame, crop: bool, runs: int) -> tuple[float, float] | None:
    """PCL 1.13's VoxelGrid and SOR medians (ms) on one frame's cloud (``pclbench``), or None without it."""
    exe = shutil.which("pclbench")
    if exe is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.xyz"
        _cloud(frame, crop).astype("<f4").tofile(path)
        out = subprocess.run([exe, str(path), str(runs), str(LEAF_M), str(SOR_K), str(SOR_STD)], capture_output=True,
                             text=True, check=True).stdout
    words = out.split("median ms:")[1].split()
    return float(words[words.index("vg") + 1]), float(words[words.index("sor") + 1])


def exact_vs_pcl(frames: list[DepthFrame], console: Console, repeats: int = 7) -> dict[str, float]:
    """The exact VG + SOR chain against PCL 1.13 on the same clouds, frame by frame in turn (so both see the same
    load): prints 'VG+SOR exact cropped frame ms' (and whole frame) with the ratio to PCL; returns the medians."""
    found: dict[str, float] = {}
    table = Table(title=f"Exact VG+SOR vs PCL 1.13 (pclbench), same clouds, interleaved, this run: ms median over "
                        f"{len(frames)} frames × {repeats}, one core")
    for col in ("frame", "VG", "SOR", "VG+SOR", "PCL VG", "PCL SOR", "PCL VG+SOR", "× PCL (VG+SOR)", "× PCL (SOR)"):
        table.add_column(col, justify="right")
    for crop in (True, False):
        chain, chain2 = _exact_stages(crop), _exact_stages(crop, threads=SOR_THREADS)
        chain(frames[0])
        chain2(frames[0])
        ours: Stat = {}
        ours2: Stat = {}
        pcl_vg: list[float] = []
        pcl_sor: list[float] = []
        differ = 0
        for frame in frames:
            for _ in range(repeats):
                stages, tip = chain(frame)
                stages2, tip2 = chain2(frame)
                _record(ours, stages)
                _record(ours2, stages2)
                differ += int(not np.array_equal(tip, tip2))
            p = _pcl_frame(frame, crop, repeats)
            if p is not None:
                pcl_vg.append(p[0])
                pcl_sor.append(p[1])
        where = "cropped" if crop else "whole"
        vg, sor, tot = (float(np.median(ours[key])) for key in ("voxel", "sor", "total"))
        found[f"{where} ms"] = tot
        line = f"VG+SOR exact {where} frame ms: {tot:.2f} (VG {vg:.2f}, SOR {sor:.2f})"
        cells = [f"{where} frame", f"{vg:.2f}", f"{sor:.2f}", f"{tot:.2f}"]
        if pcl_vg:
            p_vg, p_sor = float(np.median(pcl_vg)), float(np.median(pcl_sor))
            found[f"{where} pcl ms"] = p_vg + p_sor
            found[f"{where} ratio"] = (p_vg + p_sor) / tot
            line += f"; PCL 1.13 {p_vg + p_sor:.2f} (VG {p_vg:.2f}, SOR {p_sor:.2f}): {(p_vg + p_sor) / tot:.1f}× PCL"
            cells += [f"{p_vg:.2f}", f"{p_sor:.2f}", f"{p_vg + p_sor:.2f}", f"{(p_vg + p_sor) / tot:.1f}",
                      f"{p_sor / sor:.1f}"]
        else:
            line += "; PCL not installed (pclbench, ../shared/tools/pcl-oracle/build.sh)"
            cells += ["", "", "", "", ""]
        table.add_row(*cells)
        print(line)
        vg2, sor2, tot2 = (float(np.median(ours2[key])) for key in ("voxel", "sor", "total"))
        found[f"{where} ms, SOR on {SOR_THREADS} threads"] = tot2
        same = "the same nearest point every time" if differ == 0 else f"A DIFFERENT NEAREST POINT {differ} times"
        print(f"VG+SOR exact {where} frame ms, SOR on {SOR_THREADS} threads (perception.sor.threads: "
              f"{SOR_THREADS}): {tot2:.2f} (VG {vg2:.2f}, SOR {sor2:.2f}; {same})")
    console.print(table)
    return found


def main() -> None:
    """Run every chain on the same frames and print the tables (FOLLOW_BENCH_QUICK=1: the exact chain against PCL
    only)."""
    _one_core()
    frames = _frames()
    console = Console(width=170)
    if os.environ.get("FOLLOW_BENCH_QUICK") == "1":
        exact_vs_pcl(frames, console)
        return
    exact_vs_pcl(frames, console)
    for crop in (True, False):
        where = f"cropped to {CROP_M[0]}–{CROP_M[1]} m" if crop else "whole frame (no crop)"
        crop_set = [] if crop else ["perception.crop.enabled=false"]
        chains = {
            "fast robust (organized)": _pipeline_chain("robust", crop_set),
            "exact VG+SOR (vg_sor profile)": _pipeline_chain("vg_sor", crop_set),
            "exact VG+SOR stages": _exact_stages(crop),
            "open3d VG+SOR": _open3d_chain(crop),
            "cKDTree SOR (scipy)": _ckdtree_sor(crop),
            "numpy cloud + crop (two-step)": _numpy_cloud(crop),
            "open3d create_from_depth_image": _open3d_cloud(crop),
        }
        results = {}
        for name, chain in chains.items():
            repeats = 1 if name.startswith(("open3d", "cKDTree")) and not crop else REPEATS
            results[name] = _measure(chain, frames, repeats)
        pcl = _pcl(frames, crop)
        stages = ["cloud", "crop", "voxel", "sor", "nearest", "total"]
        table = Table(title=f"Perception, {where}: ms median / p95 per stage, {len(frames)} synthetic Kinect v2 frames "
                            f"({', '.join(SCENARIOS)}), one core")
        for col in ("chain", *stages, "tip error median / p95 mm"):
            table.add_column(col, justify="right")
        for name, (stats, errors) in results.items():
            err = np.array(errors)
            err_text = f"{np.nanmedian(err):.1f} / {np.nanpercentile(err, 95):.1f}" if np.isfinite(err).any() else "—"
            table.add_row(name, *(_fmt(stats.get(s)) for s in stages), err_text)
        if pcl is not None:
            table.add_row("PCL 1.13 (pclbench)", "", "", f"{pcl['voxel']:.2f}", f"{pcl['sor']:.2f}", "",
                          f"{pcl['total']:.2f}", "")
        console.print(table)
        ex = results["exact VG+SOR stages"][0]
        ex_total = float(np.median(ex["total"]))
        o3d_total = float(np.median(np.add(results["open3d VG+SOR"][0]["voxel"], results["open3d VG+SOR"][0]["sor"])))
        fast_total = float(np.median(results["fast robust (organized)"][0]["total"]))
        ratios = Table(title=f"Ratios ({where}, medians, this run)")
        ratios.add_column("comparison")
        ratios.add_column("×", justify="right")
        ratios.add_row("exact VG+SOR vs open3d VG+SOR", f"{o3d_total / ex_total:.1f}")
        kd_sor = float(np.median(results["cKDTree SOR (scipy)"][0]["sor"]))
        ratios.add_row("exact SOR vs cKDTree SOR", f"{kd_sor / float(np.median(ex['sor'])):.1f}")
        if pcl is not None:
            ratios.add_row("exact VG+SOR vs PCL VG+SOR", f"{pcl['total'] / ex_total:.1f}")
        else:
            ratios.add_row("exact VG+SOR vs PCL VG+SOR", "PCL not installed")
        key = "crop" if crop else "cloud"
        one_pass = float(np.median(results["exact VG+SOR (vg_sor profile)"][0][key]))
        for name in ("numpy cloud + crop (two-step)", "open3d create_from_depth_image"):
            other = float(np.median(results[name][0][key]))
            ratios.add_row(f"one-pass depth → {'cropped ' if crop else ''}cloud vs {name}", f"{other / one_pass:.1f}")
        vg_sor_total = float(np.median(results["exact VG+SOR (vg_sor profile)"][0]["total"]))
        ratios.add_row("fast robust fingertip vs vg_sor profile (whole chain)", f"{vg_sor_total / fast_total:.0f}")
        console.print(ratios)
    hops_table(console)


if __name__ == "__main__":
    main()
