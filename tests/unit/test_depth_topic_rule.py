"""The one rule that picks a recording's depth and CameraInfo topics by schema (`follow replay`, `view`, `import`)."""

from __future__ import annotations

import pytest

from follow.errors import ConfigError, RecordingError
from follow.formats.mcap_reader import choose_depth_topic, choose_info_topic
from follow.formats.rosmsg import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, POINT_CLOUD2

POSE = "geometry_msgs/msg/PoseStamped"


@pytest.mark.parametrize(("topics", "depth", "info"), [
    ({"/camera/depth/image_rect_raw": IMAGE, "/camera/depth/camera_info": CAMERA_INFO,
      "/camera/color/image_raw": IMAGE}, "/camera/depth/image_rect_raw", "/camera/depth/camera_info"),
    ({"/cam/depth/image_raw/compressedDepth": COMPRESSED_IMAGE, "/cam/depth/image_raw/compressed": COMPRESSED_IMAGE,
      "/cam/depth/camera_info": CAMERA_INFO}, "/cam/depth/image_raw/compressedDepth", "/cam/depth/camera_info"),
    ({"/cam/depth/image_raw": IMAGE, "/cam/depth/image_raw/compressedDepth": COMPRESSED_IMAGE,
      "/cam/depth/camera_info": CAMERA_INFO}, "/cam/depth/image_raw", "/cam/depth/camera_info"),
    # iai_kinect2 publishes several depth images: the sd rectified one, with the sd camera info
    ({"/kinect2/sd/image_depth": IMAGE, "/kinect2/sd/image_depth_rect": IMAGE, "/kinect2/hd/image_depth_rect": IMAGE,
      "/kinect2/sd/points": POINT_CLOUD2, "/kinect2/hd/camera_info": CAMERA_INFO,
      "/kinect2/sd/camera_info": CAMERA_INFO}, "/kinect2/sd/image_depth_rect", "/kinect2/sd/camera_info"),
    ({"/kinect2/sd/image_depth_rect/compressedDepth": COMPRESSED_IMAGE,
      "/kinect2/hd/image_depth_rect/compressedDepth": COMPRESSED_IMAGE, "/kinect2/sd/points": POINT_CLOUD2,
      "/kinect2/sd/camera_info": CAMERA_INFO}, "/kinect2/sd/image_depth_rect/compressedDepth", "/kinect2/sd/camera_info"),
    ({"/kinect2/sd/points": POINT_CLOUD2}, "/kinect2/sd/points", None),
    ({"/lidar/points": POINT_CLOUD2, "/odom": POSE}, "/lidar/points", None),
    # an Image not named as depth is taken only when it is the only one, with the only camera info
    ({"/image": IMAGE, "/other/camera_info": CAMERA_INFO}, "/image", "/other/camera_info"),
])
def test_the_choice(topics: dict[str, str], depth: str, info: str | None) -> None:
    assert choose_depth_topic(topics) == depth
    assert choose_info_topic(topics, depth) == info


def test_several_candidates_or_none_are_clear_errors() -> None:
    with pytest.raises(ConfigError, match=r"several depth topics: /a/depth, /b/depth.*--depth-topic"):
        choose_depth_topic({"/b/depth": IMAGE, "/a/depth": IMAGE}, None, "x.mcap")
    with pytest.raises(ConfigError, match="none is named as depth: /a, /b"):
        choose_depth_topic({"/a": IMAGE, "/b": IMAGE}, None, "x.mcap")
    with pytest.raises(RecordingError, match=r"x.mcap has no depth \(no sensor_msgs/msg/Image or PointCloud2"):
        choose_depth_topic({"/odom": POSE}, None, "x.mcap")
    with pytest.raises(RecordingError, match="--depth-topic"):  # a compressed image not named as depth
        choose_depth_topic({"/camera/image/compressed": COMPRESSED_IMAGE}, None, "x.mcap")


def test_forced_topics_are_checked() -> None:
    topics = {"/a": IMAGE, "/a/camera_info": CAMERA_INFO, "/b": IMAGE, "/odom": POSE}
    assert choose_depth_topic(topics, "/b") == "/b"
    with pytest.raises(ConfigError, match="is not in"):
        choose_depth_topic(topics, "/c")
    with pytest.raises(ConfigError, match="not an Image"):
        choose_depth_topic(topics, "/odom")
    assert choose_info_topic(topics, "/b", "/a/camera_info") == "/a/camera_info"
    with pytest.raises(ConfigError, match="not a CameraInfo topic"):
        choose_info_topic(topics, "/b", "/odom")
    # several camera infos, none beside the depth: none is guessed
    assert choose_info_topic({"/x/camera_info": CAMERA_INFO, "/y/camera_info": CAMERA_INFO, "/d/depth": IMAGE},
                             "/d/depth") is None
