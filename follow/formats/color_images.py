"""Registered colour for recordings: the Kinect v2's BGRX image as a raw ``bgra8`` Image or a JPEG CompressedImage.

Topics follow iai_kinect2 and image_transport: ``<ns>/image_color_rect`` (raw) beside ``<ns>/image_depth_rect``, and
``<ns>/image_color_rect/compressed`` with format ``"bgr8; jpeg compressed bgr8"`` (what Foxglove, rqt and
``image_transport republish`` decode). JPEG is lossy; colour is a side channel the engine never reads.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from follow.formats import rosmsg
from follow.formats.mcap_recorder import McapRecorder

COLOR_FORMATS = ("raw", "jpeg")
JPEG_FORMAT = "bgr8; jpeg compressed bgr8"
# on-disk bytes a 512×424 colour frame takes, with margin, for the free-space check before capture
BYTES_PER_COLOR_FRAME_ESTIMATE = {"raw": 900_000, "jpeg": 120_000}


def color_topic_for(depth_topic: str) -> str:
    """The registered colour topic beside a depth topic (iai_kinect2: ``/kinect2/sd/image_color_rect``)."""
    return depth_topic.rsplit("/", 1)[0] + "/image_color_rect"


def bgra_image_msg(bgrx: NDArray[np.uint8], stamp_s: float, frame_id: str) -> Any:
    """sensor_msgs/Image ``bgra8`` of an (H, W, 4) uint8 image (libfreenect2's registered colour is BGRX)."""
    t = rosmsg.typestore().types
    ns = max(0, round(stamp_s * 1e9))
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                      frame_id=frame_id)
    h, w = bgrx.shape[:2]
    return t[rosmsg.IMAGE](header=header, height=h, width=w, encoding="bgra8", is_bigendian=0, step=w * 4,
                           data=np.ascontiguousarray(bgrx, dtype=np.uint8).reshape(-1))


def jpeg_of_bgrx(bgrx: NDArray[np.uint8], quality: int) -> bytes:
    """Baseline JPEG (libjpeg-turbo via Pillow, 4:2:0) of an (H, W, 4) BGRX image; ``quality`` 1–100."""
    img = np.ascontiguousarray(bgrx, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 4:
        raise ValueError(f"registered colour must be (H, W, 4) BGRX, got {img.shape}")
    h, w = img.shape[:2]
    rgb = Image.frombuffer("RGB", (w, h), img, "raw", "BGRX", 0, 1)
    out = io.BytesIO()
    rgb.save(out, "JPEG", quality=int(quality))
    return out.getvalue()


def write_color(recorder: McapRecorder, depth_topic: str, bgrx: NDArray[np.uint8], stamp_s: float, frame_id: str,
                color_format: str = "raw", jpeg_quality: int = 90) -> None:
    """Write one registered colour frame beside ``depth_topic`` in ``color_format`` ("raw" | "jpeg")."""
    topic = color_topic_for(depth_topic)
    if color_format == "raw":
        recorder.write(topic, rosmsg.IMAGE, bgra_image_msg(bgrx, stamp_s, frame_id), stamp_s)
    elif color_format == "jpeg":
        parts = rosmsg.compressed_image_cdr_parts(stamp_s, frame_id, JPEG_FORMAT, jpeg_of_bgrx(bgrx, jpeg_quality))
        recorder.write_cdr(topic + "/compressed", rosmsg.COMPRESSED_IMAGE, parts, stamp_s)
    else:
        raise ValueError(f"colour format {color_format!r} is unknown: use one of {', '.join(COLOR_FORMATS)}")
