"""`follow import`: convert a bag, an MCAP, a PCD or depth images into a follow depth recording (ROS 2 MCAP).

The output holds ``sensor_msgs/Image`` depth (16UC1 millimetres when the source's depths are whole millimetres,
else 32FC1 metres) and ``sensor_msgs/CameraInfo`` on the iai_kinect2 topic names (``ImportOptions``), with
metadata naming the source and the importer; ``follow replay`` reads it like any recording.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from follow.errors import RecordingError
from follow.formats.detect import KINDS, detect_kind
from follow.formats.mcap_recorder import McapRecorder, session_metadata
from follow.formats.mcap_writer import chunk_compression_for
from follow.formats.preflight import check_writable
from follow.frames import DepthFrame
from follow.importers.base import DepthSource, ImportOptions, ImportSummary
from follow.importers.intrinsics import Intrinsics, load_intrinsics
from follow.importers.pointcloud import as_millimetres_if_exact

Progress = Callable[[int, int], None]


def open_source(src: str | Path, options: ImportOptions | None = None, kind: str | None = None) -> DepthSource:
    """The depth source behind ``src`` (``kind`` one of :data:`KINDS`, detected when None)."""
    path = Path(src)
    opts = options or ImportOptions()
    kind = kind or detect_kind(path)
    if kind in ("mcap", "rosbag1", "rosbag2"):
        from follow.importers.bags import open_bag

        if kind == "rosbag2" and path.is_file() and (path.parent / "metadata.yaml").is_file():
            path = path.parent
        return open_bag(path, kind, opts)
    if kind == "images":
        from follow.importers.images import ImageSequence

        return ImageSequence(path, opts)
    if kind == "pcd":
        from follow.importers.pcdfile import PcdFrame

        return PcdFrame(path, opts)
    raise RecordingError(f"unknown source kind {kind!r}", f"use one of {', '.join(KINDS)}")


def normalised_frame(frame: DepthFrame) -> DepthFrame:
    """Depth as 16UC1 millimetres when that is exact, else float32 metres (what the MCAP Image can carry losslessly)."""
    if frame.depth.dtype == np.uint16 and abs(frame.depth_unit_m - 0.001) < 1e-12:
        return frame
    depth_m = frame.depth.astype(np.float32) * np.float32(frame.depth_unit_m)
    if frame.depth.dtype == np.uint16:
        depth_m[frame.depth == 0] = np.nan
    mm = as_millimetres_if_exact(depth_m)
    if mm is not None:
        return DepthFrame(stamp_s=frame.stamp_s, depth=mm, depth_unit_m=0.001, info=frame.info, index=frame.index)
    return DepthFrame(stamp_s=frame.stamp_s, depth=depth_m, depth_unit_m=1.0, info=frame.info, index=frame.index)


def import_source(src: str | Path, output: str | Path, options: ImportOptions | None = None, *, force: bool = False,
                  kind: str | None = None, progress: Progress | None = None) -> ImportSummary:
    """Convert ``src`` into the depth recording ``output``; a FollowError (one line) when it has no usable depth.

    Nothing is written when the source is refused before its first frame.
    """
    opts = options or ImportOptions()
    src_path, out = Path(src), Path(output)
    if src_path.resolve() == out.resolve():
        raise RecordingError(f"the output {out} is the source itself", "choose another -o path")
    compression, level = chunk_compression_for(opts.depth_format)  # an unknown format is refused before anything
    check_writable(out, force)
    source = open_source(src_path, opts, kind)
    summary = ImportSummary(source=src_path, output=out, kind=source.kind, details=dict(source.details))
    frames = source.frames()
    first = next(frames, None)
    if first is None:
        raise RecordingError(f"{src_path} yielded no usable depth frame ({source.skipped} skipped)",
                             "see the warnings above; check --depth-topic and the intrinsics")
    first = normalised_frame(first)
    if opts.depth_format == "rvl" and first.depth.dtype != np.uint16:
        raise RecordingError(f"{src_path} has depth that is not whole millimetres (unit {first.depth_unit_m:g} m): "
                             "rvl stores millimetres only", "import it with --depth-format raw (float metres)")
    meta = session_metadata("recording", "", {"source": str(src_path), "importer": source.kind,
                                              "depth_format": opts.depth_format, **{
        f"import.{k}": v for k, v in source.details.items()}})
    meta.pop("follow.profile", None)
    t_first = first.stamp_s
    with McapRecorder(out, force=force, metadata=meta, compression=compression, compression_level=level) as rec:
        frame: DepthFrame | None = first
        while frame is not None:
            rec.write_depth(normalised_frame(frame), opts.depth_topic_name, opts.info_topic_name, opts.depth_format)
            summary.frames += 1
            summary.duration_s = frame.stamp_s - t_first
            summary.width, summary.height = frame.info.width, frame.info.height
            if progress is not None:
                progress(summary.frames, source.total)
            frame = next(frames, None)
        summary.skipped = source.skipped
        rec.add_metadata("follow.summary", {"frames": str(summary.frames), "skipped_frames": str(summary.skipped),
                                            "dropped_frames": "0", "duration_s": f"{summary.duration_s:.6f}"})
    summary.details = dict(source.details)
    summary.bytes_written = out.stat().st_size
    return summary


__all__ = ["KINDS", "ImportOptions", "ImportSummary", "Intrinsics", "detect_kind", "import_source",
           "load_intrinsics", "open_source"]
