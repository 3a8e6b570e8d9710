"""Registered colour encoding and what a recording with colour needs on disk."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from follow.formats.color_images import color_topic_for, jpeg_of_bgrx
from follow.profile import CameraConfig
from follow.sessions.record import bytes_per_frame_estimate


def test_jpeg_keeps_the_channel_order_of_bgrx() -> None:
    bgrx = np.zeros((16, 24, 4), np.uint8)
    bgrx[..., 0] = 250  # blue
    bgrx[:8, :, 2] = 240  # red on the top half
    rgb = np.asarray(Image.open(io.BytesIO(jpeg_of_bgrx(bgrx, 95)))).astype(int)
    assert rgb.shape == (16, 24, 3)
    assert np.abs(rgb[12, 12] - [0, 0, 250]).max() <= 6 and np.abs(rgb[2, 12] - [240, 0, 250]).max() <= 6


def test_quality_trades_size_for_error() -> None:
    rng = np.random.default_rng(1)
    bgrx = rng.integers(0, 256, (64, 64, 4), dtype=np.uint8)
    low, high = jpeg_of_bgrx(bgrx, 20), jpeg_of_bgrx(bgrx, 95)
    assert len(low) < len(high)
    rgb = bgrx[:, :, 2::-1].astype(int)
    err = [np.abs(np.asarray(Image.open(io.BytesIO(j))).astype(int) - rgb).mean() for j in (low, high)]
    assert err[0] > err[1]


def test_only_bgrx_images_are_encoded() -> None:
    with pytest.raises(ValueError, match=r"\(H, W, 4\) BGRX"):
        jpeg_of_bgrx(np.zeros((8, 8, 3), np.uint8), 90)


def test_colour_topic_sits_beside_the_depth_topic() -> None:
    assert color_topic_for("/kinect2/sd/image_depth_rect") == "/kinect2/sd/image_color_rect"


def test_free_space_estimate_counts_the_colour() -> None:
    depth_only = bytes_per_frame_estimate(CameraConfig(type="kinect2"))
    raw = bytes_per_frame_estimate(CameraConfig(type="kinect2", registered_color=True))
    jpeg = bytes_per_frame_estimate(CameraConfig(type="kinect2", registered_color=True, color_format="jpeg"))
    assert raw - depth_only >= 512 * 424 * 4 > jpeg - depth_only > 0
    assert bytes_per_frame_estimate(CameraConfig(depth_format="rvl")) < depth_only
