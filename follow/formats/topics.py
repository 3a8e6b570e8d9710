"""The topic names of recordings and runs and image_transport's naming rules (one place for both sides)."""

from __future__ import annotations

from follow.formats import rosmsg

TRUE_TIP_TOPIC = "/follow/true_tip"  # a synthetic recording's ground truth (camera frame)
REFERENCE_POSE_TOPIC = "/follow/reference_tcp_pose"  # a reference robot's TCP, recorded beside the depth
MCAP_MAGIC = b"\x89MCAP0\r\n"
DEPTH_FORMATS = ("raw", "rvl")
COMPRESSED_DEPTH_SUFFIX = "/compressedDepth"  # image_transport's topic for compressed_depth_image_transport
TRANSPORT_SUFFIXES = (COMPRESSED_DEPTH_SUFFIX, "/compressed")


def compressed_depth_topic(depth_topic: str) -> str:
    """``/kinect2/sd/image_depth_rect`` → ``/kinect2/sd/image_depth_rect/compressedDepth`` (image_transport)."""
    return depth_topic.rstrip("/") + COMPRESSED_DEPTH_SUFFIX


def base_image_topic(topic: str) -> str:
    """The image topic under an image_transport topic: ``…/image_depth_rect/compressedDepth`` → ``…/image_depth_rect``."""
    for suffix in TRANSPORT_SUFFIXES:
        if topic.endswith(suffix) and len(topic) > len(suffix):
            return topic[: -len(suffix)]
    return topic


DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
DEPTH_IMAGE_TYPES = (rosmsg.IMAGE, rosmsg.COMPRESSED_IMAGE)
