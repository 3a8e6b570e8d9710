"""The Camera protocol every backend implements."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol, runtime_checkable

from follow.frames import CameraInfo, DepthFrame


@runtime_checkable
class Camera(Protocol):
    """A source of depth frames.

    ``frames()`` yields frames in time order until the stream ends (a recording, a scripted scenario) or the caller
    stops iterating (a live device). ``close()`` releases the device; it is safe to call twice.
    Attributes: ``info`` (intrinsics), ``dropped_frames`` (frames the device produced that were lost).
    """

    @property
    def info(self) -> CameraInfo: ...

    @property
    def dropped_frames(self) -> int: ...

    def frames(self) -> Iterator[DepthFrame]: ...

    def close(self) -> None: ...
