"""What every importer shares: the options, the source protocol, the summary."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from follow.errors import RecordingError
from follow.frames import DepthFrame
from follow.importers.intrinsics import Intrinsics


class MissingIntrinsicsError(RecordingError):
    """A source whose depth comes without usable intrinsics: they must be given (--fx --fy --cx --cy or a file)."""


@dataclass(frozen=True)
class ImportOptions:
    """How to read a source.

    Attributes:
        depth_topic, info_topic: force the depth (Image or PointCloud2) and CameraInfo topics of a bag.
        intrinsics: given intrinsics / depth unit (they override what a file or sidecar says).
        intrinsics_file: a JSON or PCL grabber XML with the intrinsics.
        rate_hz: frame rate of an image sequence without time stamps (Hz).
        depth_topic_name, info_topic_name: the topics written (iai_kinect2 names by default).
        frame_id: optical frame name for sources that have none.
        depth_encoding: how image files store depth: ``plain`` counts, or ``sun`` (SUN RGB-D's PNGs, whose 16 bits
            are rotated: millimetres = (d >> 3) | (d << 13)).
        depth_format: how the recording stores depth: ``raw`` (sensor_msgs/Image) or ``rvl`` (lossless
            compressedDepth, millimetre depth only; see :meth:`follow.formats.mcap_recorder.McapRecorder.write_depth`).
    """

    depth_topic: str | None = None
    info_topic: str | None = None
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    intrinsics_file: Path | None = None
    rate_hz: float | None = None
    depth_topic_name: str = "/kinect2/sd/image_depth_rect"
    info_topic_name: str = "/kinect2/sd/camera_info"
    frame_id: str = "camera_depth_optical_frame"
    depth_encoding: str = "plain"
    depth_format: str = "raw"


class DepthSource(Protocol):
    """A source the importer converts: depth frames plus a description of what it chose."""

    kind: str
    details: dict[str, str]
    total: int
    skipped: int

    def frames(self) -> Iterator[DepthFrame]: ...


@dataclass
class ImportSummary:
    """What an import wrote."""

    source: Path
    output: Path
    kind: str
    frames: int = 0
    skipped: int = 0
    bytes_written: int = 0
    duration_s: float = 0.0
    width: int = 0
    height: int = 0
    details: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json``."""
        return {"source": str(self.source), "output": str(self.output), "kind": self.kind, "frames": self.frames,
                "skipped": self.skipped, "bytes": self.bytes_written, "duration_s": self.duration_s,
                "width": self.width, "height": self.height, "details": dict(self.details)}
