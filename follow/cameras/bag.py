"""Camera backend that plays a ROS 1 ``.bag`` or a ROS 2 bag (sqlite3 or MCAP storage) directly, through rosbags.

The frames are those ``follow import`` would write (:func:`follow.importers.normalised_frame`: 16UC1 millimetres
when exact, else 32FC1 metres), so ``follow replay thesis.bag`` and ``follow import thesis.bag -o rec.mcap && follow
replay rec.mcap`` give the same run. Topics are found as the importer finds them (``depth_topic`` forces one).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

from follow.errors import ConfigError, RecordingError
from follow.formats.detect import bag_kind
from follow.frames import CameraInfo, DepthFrame
from follow.importers import normalised_frame, open_source
from follow.importers.base import DepthSource, ImportOptions, MissingIntrinsicsError
from follow.profile import CameraConfig


class BagCamera:
    """Depth frames of a bag in its own clock (header stamps); the first frame is read at open, for ``info``."""

    def __init__(self, path: str | Path, depth_topic: str | None = None) -> None:
        src = Path(path)
        kind = bag_kind(src)
        if kind is None:
            raise RecordingError(f"{src} is not a ROS 1 or ROS 2 bag", "give a .bag, a ROS 2 bag folder or an MCAP")
        try:
            self._source: DepthSource = open_source(src, ImportOptions(depth_topic=depth_topic), kind)
        except MissingIntrinsicsError as exc:  # replay has no intrinsics options: import takes them
            raise MissingIntrinsicsError(exc.what, f"convert it with `follow import {src} -o REC.mcap` and the intrinsics "
                                           "(--fx --fy --cx --cy or --intrinsics FILE), then replay REC.mcap") from None
        self._frames = self._source.frames()
        first = next(self._frames, None)
        if first is None:
            raise RecordingError(f"{src} holds no readable depth frames on "
                                 f"{self._source.details.get('depth_topic', 'its depth topic')}",
                                 "check it with `follow import` (it names the topics it found)")
        self._first: DepthFrame | None = normalised_frame(first)
        self._info = self._first.info

    @property
    def info(self) -> CameraInfo:
        """Intrinsics of the first frame (the bag's CameraInfo, or fitted to an organized PointCloud2)."""
        return self._info

    @property
    def dropped_frames(self) -> int:
        """Depth messages skipped because they could not be decoded or had no camera info yet."""
        return self._source.skipped

    @property
    def frame_count(self) -> int:
        """Depth messages on the chosen topic (an upper bound on the frames)."""
        return self._source.total

    @property
    def details(self) -> dict[str, str]:
        """What the bag reader chose (depth and info topics, message type, where the intrinsics came from)."""
        return dict(self._source.details)

    def frames(self) -> Iterator[DepthFrame]:
        """The frames in bag order; one pass (a bag camera plays once)."""
        if self._first is None:
            raise RecordingError("a bag camera plays once", "open the bag again for another pass")
        first, self._first = self._first, None
        return itertools.chain([first], (normalised_frame(f) for f in self._frames))

    def close(self) -> None:
        """Nothing to release (rosbags opens the bag per pass)."""


def open_bag_camera(config: CameraConfig) -> BagCamera:
    """Open ``config.path`` (a ROS 1 or ROS 2 bag) as a camera."""
    if not config.path:
        raise ConfigError("camera.type is 'bag' but camera.path is empty", "give the bag, e.g. --set camera.path=x.bag")
    return BagCamera(config.path, config.depth_topic)
