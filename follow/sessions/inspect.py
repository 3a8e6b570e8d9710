"""The library behind `follow filter` and `follow view`: load one frame or cloud, run a profile's chain on it,
write the filtered cloud (PCD) or a picture of the frame with the raw nearest pixel and the chosen target.

Inputs, told apart by :func:`follow.formats.detect.detect_kind` as `follow import` tells them: a PCD file (organized
or not), a depth image (16-bit PNG, TIFF, PGM or ``.npy``) or frame N of an image sequence (intrinsics and depth unit
given as :class:`~follow.importers.intrinsics.Intrinsics`), or frame N of a depth recording: any ROS 2 MCAP, ROS 1
``.bag`` or ROS 2 bag that ``replay`` reads, read as ``replay`` reads it.
An I/O module: it reads and writes files; every user error is a :class:`~follow.errors.FollowError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from follow.errors import ConfigError, RecordingError
from follow.formats.detect import BAG_KINDS, IMAGE_SUFFIXES, detect_kind
from follow.formats.mcap_reader import iter_messages, open_recording
from follow.formats.pcd import read_pcd, write_pcd
from follow.formats.preflight import check_writable
from follow.formats.rosmsg import stamp_of
from follow.formats.topics import TRUE_TIP_TOPIC
from follow.frames import CameraInfo, DepthFrame, Float32Array, FloatArray, depth_to_points, project
from follow.importers import normalised_frame, open_source
from follow.importers.base import ImportOptions, MissingIntrinsicsError
from follow.importers.images import read_depth_image
from follow.importers.intrinsics import Intrinsics
from follow.importers.pointcloud import CloudError, pinhole_camera_info
from follow.perception import Detection, make_pipeline
from follow.perception.cloud import crop_depth, finite_mask
from follow.perception.outliers import warm_up as warm_up_outliers
from follow.perception.pipeline import run_cloud_chain, surface_density
from follow.profile import PerceptionConfig, Profile
from follow.sessions.threads import thread_map

PCD_FORMATS = ("binary", "ascii", "binary_compressed")
RECORDING_KINDS = ("mcap", *BAG_KINDS)
IMAGE_FRAME_ID = "camera_depth_optical"
# a single depth image of the Kinect v2's size takes its intrinsics from there for every value not given
KINECT2_SD = CameraInfo.kinect2_sd()
# `follow filter` with stage flags and no --profile starts from no stage at all on the exact backend, as PCL's
# command-line tools (pcl_voxel_grid, pcl_outlier_removal, pcl_passthrough) run only the filter they are asked for
PCL_STYLE_BASE = ("perception.backend=exact", "perception.crop.enabled=false", "perception.voxel.enabled=false",
                  "perception.ror.enabled=false", "perception.sor.enabled=false")
PCL_STYLE_ORIGIN = "PCL-style flags without --profile"


def filter_overrides(stages: list[str], *, profile_given: bool, stage_given: bool) -> tuple[list[str], bool]:
    """`follow filter`'s stage overrides (``--set`` form, parsed from its plain options by the CLI) with the rule
    for PCL-style flags; and whether that rule applied.

    PCL-style = a stage flag (``stage_given``: voxel, sor, ror or crop) without ``--profile`` (``profile_given``
    False): then only the stages named run, on the whole cloud unless the crop is named, on the exact
    (PCL-identical) backend unless the backend is named — what PCL's tools do with the same file
    (:data:`PCL_STYLE_BASE`); the target still comes from the default profile's nearest-point settings. Otherwise
    ``stages`` override the profile's own stages and the rest of the profile (its depth crop included) stays.
    """
    pcl_style = not profile_given and stage_given
    return ([*PCL_STYLE_BASE, *stages] if pcl_style else list(stages)), pcl_style


def stage_settings(cfg: PerceptionConfig, pcl_style: bool = False) -> dict[str, str]:
    """What each stage ran with, in chain order, for the stage table: the crop always (``off`` too: it is the
    stage that changes counts most), the filters that are enabled, the nearest-point method."""
    crop = f"{cfg.crop.min_depth_m:g}–{cfg.crop.max_depth_m:g} m" if cfg.crop.enabled else "off"
    out = {"crop": f"{crop} ({PCL_STYLE_ORIGIN})" if pcl_style else crop}
    if cfg.voxel.enabled:
        out["voxel"] = f"leaf {cfg.voxel.leaf_m:g} m"
    if cfg.ror.enabled:
        out["ror"] = f"radius {cfg.ror.radius_m:g} m, min {cfg.ror.min_neighbors} neighbours"
    if cfg.sor.enabled:
        out["sor"] = f"k {cfg.sor.k}, {cfg.sor.std_mul:g} σ"
    out["nearest"] = cfg.nearest.method
    return out


@dataclass
class LoadedInput:
    """One input ready for the chain.

    Attributes:
        path: the file.
        kind: ``pcd``, ``depth-image``, ``image-sequence`` or ``recording`` (an MCAP or a bag).
        frame: a depth frame (depth images, recordings, organized pinhole PCDs), else None.
        cloud_m: the PCD's own points (``(H, W, 3)`` or ``(N, 3)`` float32, m, NaN kept), else None.
        frame_index: the frame read of a recording or an image sequence (None for other inputs).
    """

    path: Path
    kind: str
    frame: DepthFrame | None
    cloud_m: Float32Array | None = None
    frame_index: int | None = None

    @property
    def info(self) -> CameraInfo | None:
        """The intrinsics, when the input is (or was fitted as) a depth image."""
        return self.frame.info if self.frame is not None else None


def _frame_of_cloud(cloud_m: Float32Array, info: CameraInfo) -> DepthFrame:
    z = np.where(np.isfinite(cloud_m).all(axis=-1), cloud_m[..., 2], np.nan).astype(np.float32)
    return DepthFrame(0.0, z, 1.0, info)


def _no_frame(path: Path, seen: int, where: str, frame_index: int) -> RecordingError:
    return RecordingError(f"{path} has {seen} depth frames{where}; there is no frame {frame_index}",
                          f"choose --frame between 0 and {max(seen - 1, 0)}")


def _recording_frame(path: Path, frame_index: int, depth_topic: str | None) -> DepthFrame:
    reader = open_recording(path, depth_topic)
    seen = 0
    for frame in reader.frames():
        if frame.index == frame_index:
            if frame.true_tip_m is None:
                frame.true_tip_m = _true_tip_at(path, frame.stamp_s)
            return frame
        seen += 1
    raise _no_frame(path, seen, f" on {reader.depth_topic}", frame_index)


def _bag_frame(path: Path, kind: str, frame_index: int, depth_topic: str | None) -> DepthFrame:
    """Frame ``frame_index`` of a ROS 1 / ROS 2 bag, as `follow replay` plays it (the importer's frames)."""
    if kind == "rosbag2" and path.is_file() and (path.parent / "metadata.yaml").is_file():
        path = path.parent
    try:
        source = open_source(path, ImportOptions(depth_topic=depth_topic), kind)
    except MissingIntrinsicsError as exc:  # view has no intrinsics for bags: import takes them
        raise MissingIntrinsicsError(exc.what, f"convert it with `follow import {path} -o REC.mcap` and the intrinsics "
                                               "(--fx --fy --cx --cy or --intrinsics FILE), then view REC.mcap") from None
    return _sequence_frame(path, source.frames(), frame_index, f" on {source.details.get('depth_topic', '')}")


def _sequence_frame(path: Path, frames: Any, frame_index: int, where: str) -> DepthFrame:
    seen = 0
    for frame in frames:
        if seen == frame_index:
            return normalised_frame(frame)
        seen += 1
    raise _no_frame(path, seen, where, frame_index)


def _true_tip_at(path: Path, stamp_s: float) -> FloatArray | None:
    """The synthetic ground truth stamped ``stamp_s`` (s), wherever it lies in the file (it may follow its image)."""
    for _, _, _, msg in iter_messages(path, {TRUE_TIP_TOPIC}):
        if abs(stamp_of(msg) - stamp_s) < 1e-6:
            return np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
    return None


def image_camera_info(given: Intrinsics, width: int, height: int, source: str) -> CameraInfo:
    """The intrinsics of one ``width`` × ``height`` depth image: ``given``, each missing value taken from the Kinect
    v2 depth camera for a 512×424 image; a ConfigError naming what is missing for other sizes."""
    if (width, height) == (KINECT2_SD.width, KINECT2_SD.height):
        given = given.filled_from(KINECT2_SD)
    return given.camera_info(width, height, IMAGE_FRAME_ID, source)


def load_input(path: str | Path, *, frame_index: int | None = None, depth_topic: str | None = None,
               intrinsics: Intrinsics | None = None) -> LoadedInput:
    """Read a PCD, a depth image, or frame ``frame_index`` (default 0) of an image sequence or a depth recording
    (MCAP, ROS 1 or ROS 2 bag); the kind of input is detected from its bytes or folder layout.

    Raises:
        RecordingError: the file is missing, unreadable or of an unknown kind, or the frame does not exist.
        ConfigError: a depth image lacks intrinsics, or an option does not apply to this input.
    """
    p = Path(path)
    given = intrinsics or Intrinsics()
    kind = detect_kind(p)
    single_image = kind == "images" and p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    if frame_index is not None and (kind == "pcd" or single_image):
        raise ConfigError(f"--frame applies to recordings, bags and image sequences, not to {p.name}", "drop --frame")
    idx = 0 if frame_index is None else frame_index
    if idx < 0:
        raise ConfigError(f"--frame must be ≥ 0, got {idx}", "frames count from 0")
    if kind in RECORDING_KINDS:
        if not given.empty:
            raise ConfigError("--fx/--fy/--cx/--cy/--depth-unit/--intrinsics apply to depth images and clouds, not to "
                              "recordings", "a recording carries its CameraInfo and encoding; drop those options")
        frame = _recording_frame(p, idx, depth_topic) if kind == "mcap" else _bag_frame(p, kind, idx, depth_topic)
        return LoadedInput(p, "recording", frame, None, idx)
    if kind == "pcd":
        cloud = read_pcd(p).xyz()
        info: CameraInfo | None = None
        if cloud.ndim == 3:
            h, w = cloud.shape[:2]
            if any(v is not None for v in (given.fx, given.fy, given.cx, given.cy)):
                info = image_camera_info(given, w, h, str(p))
            else:
                try:
                    info = pinhole_camera_info(cloud, IMAGE_FRAME_ID)
                except CloudError:
                    info = None  # not a pinhole image: the cloud's own points only
        return LoadedInput(p, "pcd", _frame_of_cloud(cloud, info) if info is not None else None, cloud)
    if single_image:
        depth = read_depth_image(p)
        h, w = depth.shape
        info = image_camera_info(given, w, h, str(p))
        return LoadedInput(p, "depth-image", DepthFrame(0.0, depth, given.unit_for(depth), info))
    source = open_source(p, ImportOptions(intrinsics=given, frame_id=IMAGE_FRAME_ID), kind)
    return LoadedInput(p, "image-sequence", _sequence_frame(p, source.frames(), idx, ""), None, idx)


@dataclass
class FilterSummary:
    """What `follow filter` did.

    Attributes:
        source, kind, frame_index: the input.
        profile, backend: the profile's name and the backend that ran (``exact`` for unorganized clouds).
        output: the PCD written (None when not written).
        stage_points: points after each stage (``input``, ``valid``, ``crop``, ``voxel``, ``ror``, ``sor``).
        stage_ms: compute time per stage (ms, one run after warm-up).
        target_m, confidence, reason: the chosen target (camera frame, m), 0..1, why there is none.
        raw_nearest_m: the plain nearest valid point of the unfiltered input (m).
        true_tip_m: the ground truth of synthetic recordings, else None.
        points_written: points in the output cloud.
        notes: remarks for the user (a backend that could not run, …).
        pcl_style: the stages came from PCL-style flags without a profile (:func:`filter_overrides`); ``profile``
            is then the default profile that supplied the nearest-point settings only.
        settings: what each stage ran with (:func:`stage_settings`), e.g. ``{"crop": "off (PCL-style flags without
            --profile)", "voxel": "leaf 0.01 m", "nearest": "robust"}``.
    """

    source: Path
    kind: str
    frame_index: int | None
    profile: str
    backend: str
    output: Path | None
    stage_points: dict[str, int]
    stage_ms: dict[str, float]
    target_m: FloatArray | None
    confidence: float
    reason: str
    raw_nearest_m: FloatArray | None
    true_tip_m: FloatArray | None = None
    points_written: int = 0
    notes: list[str] = field(default_factory=list)
    pcl_style: bool = False
    settings: dict[str, str] = field(default_factory=dict)

    @property
    def total_ms(self) -> float:
        """Sum of the stage times (ms)."""
        return float(sum(self.stage_ms.values()))

    @property
    def target_error_mm(self) -> float | None:
        """Distance from the target to the ground truth (mm), when both exist."""
        return _dist_mm(self.target_m, self.true_tip_m)

    @property
    def raw_error_mm(self) -> float | None:
        """Distance from the raw nearest point to the ground truth (mm), when both exist."""
        return _dist_mm(self.raw_nearest_m, self.true_tip_m)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"source": str(self.source), "kind": self.kind, "frame": self.frame_index, "profile": self.profile,
                "backend": self.backend, "output": str(self.output) if self.output else None,
                "points_written": self.points_written, "stage_points": self.stage_points,
                "stage_ms": {k: round(v, 4) for k, v in self.stage_ms.items()}, "total_ms": round(self.total_ms, 4),
                "target_m": _plain(self.target_m), "confidence": round(self.confidence, 4), "reason": self.reason,
                "raw_nearest_m": _plain(self.raw_nearest_m), "true_tip_m": _plain(self.true_tip_m),
                "target_error_mm": self.target_error_mm, "raw_error_mm": self.raw_error_mm, "notes": self.notes,
                "pcl_style": self.pcl_style, "settings": self.settings}


def _plain(p: FloatArray | None) -> list[float] | None:
    return None if p is None else [float(x) for x in p]


def _dist_mm(a: FloatArray | None, b: FloatArray | None) -> float | None:
    return None if a is None or b is None else float(np.linalg.norm(np.asarray(a) - np.asarray(b)) * 1000.0)


def _filters_enabled(cfg: PerceptionConfig) -> bool:
    return cfg.voxel.enabled or cfg.ror.enabled or cfg.sor.enabled


def _warm(cfg: PerceptionConfig, loaded: LoadedInput) -> None:
    """Load numba kernels and run the chain once on a tiny frame of the same kind, so the timed run is warm."""
    if cfg.sor.enabled or cfg.ror.enabled:
        warm_up_outliers()
    if loaded.frame is not None and cfg.backend == "fast":
        make_pipeline(cfg, loaded.frame.info)  # compiles/loads the fast kernels


def run_chain(cfg: PerceptionConfig, loaded: LoadedInput) -> tuple[Detection, Float32Array, str]:
    """Run the chain on a loaded input: the Detection (timed per stage), the filtered cloud, the backend that ran.

    A depth frame goes through :func:`make_pipeline` as the engine runs it; a PCD's own points go through the exact
    chain (:func:`run_cloud_chain`) so that the output is PCL's on that file, except that the fast backend's robust
    target of an organized PCD comes from its depth image.
    """
    _warm(cfg, loaded)
    timer = time.perf_counter
    frame = loaded.frame
    if loaded.cloud_m is None:
        assert frame is not None
        if cfg.backend == "fast" and not _filters_enabled(cfg):
            det = make_pipeline(cfg, frame.info, timer).process(frame)
            cloud = depth_to_points(frame.depth_m(), frame.info).reshape(-1, 3)
            cloud = cloud[finite_mask(cloud)]
            if cfg.crop.enabled:
                cloud = crop_depth(cloud, cfg.crop.min_depth_m, cfg.crop.max_depth_m)
            return det, cloud, "fast"
        det = make_pipeline(cfg, frame.info, timer, keep_cloud=True,
                            parallel=thread_map(cfg.sor.threads)).process(frame)
        assert det.cloud_m is not None
        return det, det.cloud_m, "exact"
    leaf = cfg.voxel.leaf_m if cfg.voxel.enabled else None
    density = surface_density(frame.info.fx, frame.info.fy, leaf) if frame is not None else None
    det = run_cloud_chain(loaded.cloud_m, cfg, density, timer, parallel=thread_map(cfg.sor.threads))
    assert det.cloud_m is not None
    cloud = det.cloud_m
    if cfg.backend == "fast" and not _filters_enabled(cfg) and frame is not None:
        fast = make_pipeline(cfg, frame.info, timer).process(frame)
        fast.stage_points = det.stage_points
        return fast, cloud, "fast"
    return det, cloud, "exact"


def filter_input(profile: Profile, source: str | Path, output: str | Path | None, *, frame_index: int | None = None,
                 depth_topic: str | None = None, intrinsics: Intrinsics | None = None,
                 data_format: str = "binary", force: bool = False, pcl_style: bool = False) -> FilterSummary:
    """Run ``profile``'s perception chain on one input and write the filtered cloud as PCD (like PCL's tools).

    Args:
        profile: the resolved profile (its ``perception`` section is used).
        source: a ``.pcd``, a depth image or image sequence, or a recording (MCAP, ROS 1 or ROS 2 bag).
        output: the PCD to write; None writes nothing.
        frame_index: the frame of a recording or image sequence (default 0).
        depth_topic: the recording's depth topic when it has several.
        intrinsics: intrinsics and depth unit of a depth image, image sequence or organized cloud.
        data_format: ``binary``, ``ascii`` or ``binary_compressed``.
        force: overwrite an existing output.
        pcl_style: ``profile`` was resolved from PCL-style flags (:func:`filter_overrides`); said in ``settings``.
    """
    if data_format not in PCD_FORMATS:
        raise ConfigError(f"--format {data_format!r} is not a PCD data format", f"choose {', '.join(PCD_FORMATS)}")
    out = Path(output) if output is not None else None
    if out is not None:
        check_writable(out, force)
    loaded = load_input(source, frame_index=frame_index, depth_topic=depth_topic, intrinsics=intrinsics)
    cfg = profile.perception
    notes = []
    if loaded.kind == "pcd" and loaded.frame is None and cfg.backend == "fast":
        notes.append("the fast backend needs an organized pinhole cloud; the exact backend ran")
    if loaded.kind == "pcd" and loaded.frame is None and cfg.nearest.method == "robust":
        notes.append("no intrinsics for this cloud: the robust target needs min_support points only")
    det, cloud, backend = run_chain(cfg, loaded)
    if out is not None:
        write_pcd(out, cloud, data_format=data_format)
    truth = loaded.frame.true_tip_m if loaded.frame is not None else None
    return FilterSummary(loaded.path, loaded.kind, loaded.frame_index, profile.name, backend, out,
                         dict(det.stage_points), dict(det.stage_ms), det.point_m, det.confidence, det.reason,
                         det.raw_nearest_m, truth, len(cloud), notes, pcl_style, stage_settings(cfg, pcl_style))


@dataclass
class ViewSummary:
    """What `follow view` drew: pixels ``(u, v)`` and points (m) of the raw nearest pixel, the target, the truth."""

    source: Path
    frame_index: int | None
    profile: str
    output: Path
    raw_nearest_px: tuple[float, float] | None
    raw_nearest_m: FloatArray | None
    target_px: tuple[float, float] | None
    target_m: FloatArray | None
    confidence: float
    reason: str
    true_tip_px: tuple[float, float] | None = None
    true_tip_m: FloatArray | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"source": str(self.source), "frame": self.frame_index, "profile": self.profile,
                "output": str(self.output), "raw_nearest_px": self.raw_nearest_px,
                "raw_nearest_m": _plain(self.raw_nearest_m), "target_px": self.target_px,
                "target_m": _plain(self.target_m), "confidence": round(self.confidence, 4), "reason": self.reason,
                "true_tip_px": self.true_tip_px, "true_tip_m": _plain(self.true_tip_m),
                "target_error_mm": _dist_mm(self.target_m, self.true_tip_m)}


def _px(p: FloatArray | None, info: CameraInfo) -> tuple[float, float] | None:
    if p is None or not (p[2] > 0):
        return None
    uv = project(np.asarray(p, dtype=np.float64)[None, :], info)[0]
    return float(uv[0]), float(uv[1])


def view_input(profile: Profile, source: str | Path, output: str | Path, *, frame_index: int | None = None,
               depth_topic: str | None = None, intrinsics: Intrinsics | None = None,
               force: bool = False) -> ViewSummary:
    """Draw one depth frame with the raw nearest pixel and the profile's chosen target marked (a PNG for people).

    Args: as :func:`filter_input`; ``output`` is the image to write (PNG, or any format matplotlib writes).
    """
    out = Path(output)
    check_writable(out, force)
    loaded = load_input(source, frame_index=frame_index, depth_topic=depth_topic, intrinsics=intrinsics)
    if loaded.frame is None:
        raise ConfigError(f"{loaded.path} is an unorganized cloud: there is no image to draw",
                          "give a depth image, a recording, or an organized PCD (or use `follow filter`)")
    det, _, backend = run_chain(profile.perception, loaded)
    frame = loaded.frame
    info = frame.info
    s = ViewSummary(loaded.path, loaded.frame_index, profile.name, out, _px(det.raw_nearest_m, info),
                    det.raw_nearest_m, _px(det.point_m, info), det.point_m, det.confidence, det.reason,
                    _px(frame.true_tip_m, info), frame.true_tip_m)
    title = f"{loaded.path.name}" + (f" frame {loaded.frame_index}" if loaded.frame_index is not None else "") + \
        f" — profile {profile.name} ({backend})"
    draw_view(frame.depth_m(), s, profile.perception, info.fx, title, out)
    return s


def draw_view(depth_m: Float32Array, s: ViewSummary, cfg: PerceptionConfig, fx_px: float, title: str,
              path: Path) -> None:
    """Write the depth image (turbo colormap, near = red, invalid = black) with the markers and a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = depth_m.shape
    valid = np.isfinite(depth_m)
    with np.errstate(invalid="ignore"):
        inside = valid & ((depth_m >= cfg.crop.min_depth_m) & (depth_m <= cfg.crop.max_depth_m)
                          if cfg.crop.enabled else valid)
    shown = depth_m[inside]
    # colours span the depths actually seen in the crop, so near and far parts of a person differ visibly
    lo, hi = (float(np.percentile(shown, 0.5)), float(np.percentile(shown, 99.5))) if shown.size else (0.0, 1.0)
    fig_w = 9.0
    fig, ax = plt.subplots(figsize=(fig_w, fig_w * h / w * 0.92 + 1.0), dpi=110)
    ax.imshow(np.where(valid & ~inside, 0.6, np.nan), cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
    ax.set_facecolor("black")
    im = ax.imshow(np.ma.masked_where(~inside, depth_m), cmap="turbo_r", vmin=lo, vmax=max(hi, lo + 1e-3),
                   interpolation="nearest")
    bar = fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02)
    bar.set_label("depth z (m); black: no reading" + ("; grey: outside the crop" if cfg.crop.enabled else ""))
    if s.raw_nearest_px is not None and s.raw_nearest_m is not None:
        u, v = s.raw_nearest_px
        ax.scatter([u], [v], s=160, marker="X", c="magenta", edgecolors="white", linewidths=1.2, zorder=5,
                   label=f"raw nearest pixel ({u:.0f}, {v:.0f}), range {np.linalg.norm(s.raw_nearest_m):.3f} m")
    if s.target_px is not None and s.target_m is not None:
        u, v = s.target_px
        ax.scatter([u], [v], s=260, marker="o", facecolors="none", edgecolors="lime", linewidths=2.2, zorder=6,
                   label=f"chosen target ({u:.0f}, {v:.0f}), range {np.linalg.norm(s.target_m):.3f} m, "
                         f"confidence {s.confidence:.2f}")
        ax.scatter([u], [v], s=30, marker="+", c="lime", zorder=6)
        if cfg.nearest.method == "robust" and s.target_m[2] > 0:
            from matplotlib.patches import Circle

            r_px = cfg.nearest.support_radius_m * fx_px / float(s.target_m[2])
            ring = Circle((u, v), r_px, fill=False, ls="--", lw=1.2, ec="lime", zorder=6,
                          label=f"support radius {cfg.nearest.support_radius_m * 1000:.0f} mm")
            ax.add_patch(ring)
    else:
        ax.plot([], [], " ", label=f"no target: {s.reason}")
    if s.true_tip_px is not None:
        u, v = s.true_tip_px
        ax.scatter([u], [v], s=70, marker="P", c="white", edgecolors="black", linewidths=0.8, zorder=7,
                   label="true fingertip (synthetic ground truth)")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1, frameon=False)
    fig.tight_layout()
    try:
        fig.savefig(path)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"cannot write {path}: {exc}", "choose a writable -o path ending in .png") from None
    finally:
        plt.close(fig)
