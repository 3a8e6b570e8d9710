"""The Camera protocol every backend implements."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol, runtime_checkable

from follow.frames import CameraInfo, DepthFrame


@runtime_checkable
class Camera(Protocol):
    """A source of depth frames: what a camera backend implements (a recording, a scripted scene, a device).

    A backend is a class with the four members below and a factory ``open_<name>(config: CameraConfig) -> Camera``
    registered in :data:`follow.cameras.BACKENDS`; the factory opens the device (and raises a
    :class:`follow.errors.DeviceError` / :class:`follow.errors.ConfigError` naming the fix when it cannot), so
    :attr:`info` is known before the first frame. Frames are depth images in the camera's optical frame (x right,
    y down, z forward, metres), as ROS publishes them.
    """

    @property
    def info(self) -> CameraInfo:
        """The intrinsics of every frame: image size (px), focal lengths and principal point (px), the optical
        frame's name and the driver's distortion (depth is expected rectified). Constant for the stream."""
        ...

    @property
    def dropped_frames(self) -> int:
        """Frames the source produced that never reached :meth:`frames` (a device's overruns, undecodable
        recorded frames), counted since the camera opened; 0 when the backend cannot know."""
        ...

    def frames(self) -> Iterator[DepthFrame]:
        """The frames in time order (``stamp_s`` increasing, seconds in the source's clock; ``depth`` as uint16 counts
        of ``depth_unit_m`` metres or float32 metres, 0 or NaN where invalid; ``index`` counting from 0).

        A session iterates it once. It ends when the stream does (the end of a recording or scenario); a live device's
        runs until the caller stops iterating or calls :meth:`close`. A device delivers at its own rate (the caller
        keeps the newest); a recording as fast as it is read (the caller paces it by the stamps)."""
        ...

    def close(self) -> None:
        """Release the device or file; safe to call twice, and from another thread while :meth:`frames` runs."""
        ...
