"""Camera backend that plays a depth recording (any ROS 2 MCAP with depth Image + CameraInfo)."""

from __future__ import annotations

from collections.abc import Iterator

from follow.errors import ConfigError
from follow.formats.mcap_reader import RecordingReader
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig


class McapCamera:
    """Frames of a recording, in its own clock (``stamp_s`` from the image headers)."""

    def __init__(self, path: str, depth_topic: str | None = None) -> None:
        self._reader = RecordingReader(path, depth_topic)

    @property
    def info(self) -> CameraInfo:
        """Intrinsics from the recording's CameraInfo."""
        return self._reader.info

    @property
    def dropped_frames(self) -> int:
        """Frames skipped because they could not be decoded."""
        return self._reader.skipped_frames

    @property
    def frame_count(self) -> int:
        """Depth messages in the recording (an upper bound on the frames)."""
        return self._reader.frame_count

    @property
    def reader(self) -> RecordingReader:
        """The underlying reader (topics, metadata)."""
        return self._reader

    def frames(self) -> Iterator[DepthFrame]:
        """Depth frames in file order."""
        return self._reader.frames()

    def close(self) -> None:
        """Nothing to release (files are opened per pass)."""


def open_mcap(config: CameraConfig) -> McapCamera:
    """Open ``config.path`` as a camera."""
    if not config.path:
        raise ConfigError("camera.type is 'mcap' but camera.path is empty", "give the recording, e.g. --set camera.path=rec.mcap")
    return McapCamera(config.path, config.depth_topic)
