"""ROS bags and MCAP files: ROS 1 ``.bag`` and ROS 2 bags through rosbags, MCAP through follow's streaming reader.

The depth comes from a ``sensor_msgs/Image`` topic (16UC1 / mono16 millimetres or 32FC1 metres) or a
``sensor_msgs/CompressedImage`` of depth (compressed_depth_image_transport's ``compressedDepth`` rvl / png, e.g.
iai_kinect2's ``/kinect2/sd/image_depth_rect/compressedDepth``, or a 16-bit ``png``) with the
``sensor_msgs/CameraInfo`` of its namespace, or from a ``sensor_msgs/PointCloud2`` (iai_kinect2's
``/kinect2/sd/points``), converted to a depth image. The topics are chosen by
:func:`follow.formats.mcap_reader.choose_depth_topic` / :func:`~follow.formats.mcap_reader.choose_info_topic`, the
rule `follow replay` applies too; ``--depth-topic`` / ``--info-topic`` override the choice.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from follow.formats import rosmsg
from follow.formats.bags import McapMessages, MessageSource, RosbagsMessages
from follow.formats.mcap_reader import choose_depth_topic, choose_info_topic
from follow.frames import CameraInfo, DepthFrame
from follow.importers.base import ImportOptions, MissingIntrinsicsError
from follow.importers.intrinsics import Intrinsics, load_intrinsics
from follow.importers.pointcloud import CloudError, as_millimetres_if_exact, cloud_to_depth, cloud_xyz

log = logging.getLogger(__name__)


def camera_info_of(msg: Any) -> CameraInfo | None:
    """CameraInfo from a ROS 2 (``k``) or ROS 1 (``K``) message; None when its K is zero or its size unknown."""
    k = getattr(msg, "k", None)
    if k is None:
        k = getattr(msg, "K", None)
    d = getattr(msg, "d", None)
    if d is None:
        d = getattr(msg, "D", ())
    if k is None:
        return None
    kk = np.asarray(k, dtype=np.float64).reshape(-1)
    if kk.size != 9 or kk[0] <= 0 or kk[4] <= 0 or int(msg.width) <= 0 or int(msg.height) <= 0:
        return None
    return CameraInfo(width=int(msg.width), height=int(msg.height), fx=float(kk[0]), fy=float(kk[4]), cx=float(kk[2]),
                      cy=float(kk[5]), frame_id=str(msg.header.frame_id) or "camera",
                      distortion_model=str(msg.distortion_model) or "plumb_bob",
                      distortion=tuple(float(x) for x in np.asarray(d, dtype=np.float64).reshape(-1)))


class BagDepth:
    """Depth frames from a bag's Image or PointCloud2 topic."""

    def __init__(self, src: Path, source: MessageSource, kind: str, options: ImportOptions) -> None:
        self.src = src
        self.kind = kind
        self._source = source
        self._options = options
        self.depth_topic = choose_depth_topic(source.topics, options.depth_topic, src)
        self.depth_type = source.topics[self.depth_topic]
        self.is_cloud = self.depth_type == rosmsg.POINT_CLOUD2
        self.info_topic = choose_info_topic(source.topics, self.depth_topic, options.info_topic, src)
        given = load_intrinsics(options.intrinsics_file) if options.intrinsics_file else Intrinsics()
        self._given = given.overridden_by(options.intrinsics)
        if self.info_topic is None and not self._given.complete and not self.is_cloud:
            raise MissingIntrinsicsError(f"{src} has depth on {self.depth_topic} but no CameraInfo topic",
                                 "pass the intrinsics: --fx --fy --cx --cy or --intrinsics FILE")
        self._first_info = self._find_first_info() if self.info_topic and not self._given.complete else None
        if self.info_topic and not self._given.complete and not self.is_cloud and self._first_info is None:
            raise MissingIntrinsicsError(f"{src}: {self.info_topic} holds no usable CameraInfo (K is zero or missing)",
                                 "pass the intrinsics: --fx --fy --cx --cy or --intrinsics FILE")
        self.total = source.counts.get(self.depth_topic, 0)
        self.skipped = 0
        self.details = {"depth_topic": self.depth_topic, "info_topic": self.info_topic or "",
                        "depth_type": source.topics[self.depth_topic],
                        "intrinsics_from": "options" if self._given.complete else (
                            "camera_info" if self.info_topic else "fitted to the organized cloud")}

    def _find_first_info(self) -> CameraInfo | None:
        """The first valid CameraInfo (it may be logged just after the first image of the same instant)."""
        assert self.info_topic is not None
        for _, _, _, msg in self._source.messages({self.info_topic}):
            info = camera_info_of(msg) if msg is not None else None
            if info is not None:
                return info
        return None

    def _skip(self, why: str) -> None:
        self.skipped += 1
        log.warning("%s: skipping a %s message: %s", self.src, self.depth_topic, why)

    def frames(self) -> Iterator[DepthFrame]:
        """Frames in the bag's order, stamped by the message header (the log time when the header is zero)."""
        topics = {self.depth_topic} | ({self.info_topic} if self.info_topic else set())
        info = self._first_info
        index = 0
        for topic, _, log_s, msg in self._source.messages(topics):
            if msg is None:
                if topic == self.depth_topic:
                    self._skip("it could not be decoded")
                continue
            if topic == self.info_topic and topic != self.depth_topic:
                info = camera_info_of(msg) or info
                continue
            frame = self._frame(msg, log_s, info, index)
            if frame is not None:
                index += 1
                yield frame

    def _frame(self, msg: Any, log_s: float, info: CameraInfo | None, index: int) -> DepthFrame | None:
        frame_id = str(msg.header.frame_id) or self._options.frame_id
        stamp = rosmsg.stamp_of(msg) or log_s
        if self.depth_type == rosmsg.COMPRESSED_IMAGE:
            try:  # decoded first: a CompressedImage says its size only inside the payload
                depth, unit = rosmsg.depth_from_compressed(msg)
            except ValueError as exc:
                self._skip(str(exc))
                return None
            return self._image_frame(depth, unit, stamp, frame_id, info, index)
        if self.is_cloud:
            if self._given.complete:
                info = self._given.camera_info(int(msg.width), int(msg.height), frame_id, str(self.src))
            try:
                depth_m, cloud_info = cloud_to_depth(cloud_xyz(msg), info, frame_id)
            except CloudError as exc:
                self._skip(str(exc))
                return None
            mm = as_millimetres_if_exact(depth_m)
            if mm is not None:
                return DepthFrame(stamp_s=stamp, depth=mm, depth_unit_m=0.001, info=cloud_info, index=index)
            return DepthFrame(stamp_s=stamp, depth=depth_m, depth_unit_m=1.0, info=cloud_info, index=index)
        try:
            depth, unit = rosmsg.depth_from_image(msg)
        except ValueError as exc:
            if info is None:
                self._skip("no CameraInfo has arrived yet")
            else:
                self._skip(str(exc))
            return None
        return self._image_frame(depth, unit, stamp, frame_id, info, index)

    def _image_frame(self, depth: np.ndarray, unit: float, stamp: float, frame_id: str, info: CameraInfo | None,
                     index: int) -> DepthFrame | None:
        if self._given.complete:
            info = self._given.camera_info(depth.shape[1], depth.shape[0], frame_id, str(self.src))
        if info is None:
            self._skip("no CameraInfo has arrived yet")
            return None
        if depth.shape != (info.height, info.width):
            self._skip(f"it is {depth.shape[1]}×{depth.shape[0]}, the camera info says {info.width}×{info.height}")
            return None
        if self._given.depth_unit_m is not None and depth.dtype == np.uint16:
            unit = self._given.depth_unit_m
        return DepthFrame(stamp_s=stamp, depth=depth, depth_unit_m=unit, info=info, index=index)


def open_bag(src: Path, kind: str, options: ImportOptions) -> BagDepth:
    """A :class:`BagDepth` over an MCAP (``kind`` "mcap") or a rosbags-readable bag ("rosbag1", "rosbag2")."""
    source: MessageSource = McapMessages(src) if kind == "mcap" else RosbagsMessages(src)
    return BagDepth(src, source, kind, options)
