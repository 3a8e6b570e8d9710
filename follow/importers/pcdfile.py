"""One organized PCD cloud (e.g. a PCL grabber frame) as a one-frame depth recording."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from follow.errors import RecordingError
from follow.formats.pcd import read_pcd
from follow.frames import DepthFrame
from follow.importers.base import ImportOptions
from follow.importers.images import _stamp_from_name
from follow.importers.intrinsics import Intrinsics, load_intrinsics
from follow.importers.pointcloud import CloudError, as_millimetres_if_exact, cloud_to_depth


class PcdFrame:
    """The cloud's z as depth; intrinsics given, or fitted to the organized grid."""

    kind = "pcd"

    def __init__(self, src: Path, options: ImportOptions) -> None:
        self.src = src
        cloud = read_pcd(src)
        self._xyz = cloud.xyz()
        given = load_intrinsics(options.intrinsics_file) if options.intrinsics_file else Intrinsics()
        given = given.overridden_by(options.intrinsics)
        info = None
        if given.complete:
            h, w = (self._xyz.shape[:2] if cloud.organized else (given.height, given.width))
            if h is None or w is None:
                raise RecordingError(f"{src} is an unorganized cloud: its image size is unknown",
                                     "give width and height in the --intrinsics JSON file")
            info = given.camera_info(int(w), int(h), options.frame_id, str(src))
        try:
            self._depth_m, self._info = cloud_to_depth(self._xyz, info, options.frame_id)
        except CloudError as exc:
            raise RecordingError(f"{src}: {exc}", "give the intrinsics: --fx --fy --cx --cy or --intrinsics FILE") from None
        self._stamp_s = _stamp_from_name(src) or 0.0
        self.total = 1
        self.skipped = 0
        self.details = {"intrinsics_from": "options" if info is not None else "fitted to the organized cloud",
                        "fx": f"{self._info.fx:.6g}", "cx": f"{self._info.cx:.6g}", "cy": f"{self._info.cy:.6g}"}

    def frames(self) -> Iterator[DepthFrame]:
        """The single frame (uint16 millimetres when the cloud's depths are whole millimetres)."""
        mm = as_millimetres_if_exact(self._depth_m)
        if mm is not None:
            yield DepthFrame(stamp_s=self._stamp_s, depth=mm, depth_unit_m=0.001, info=self._info)
        else:
            yield DepthFrame(stamp_s=self._stamp_s, depth=self._depth_m, depth_unit_m=1.0, info=self._info)
