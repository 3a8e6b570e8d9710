"""Camera backends behind one protocol, chosen by name (the profile's ``camera.type``); imports are lazy."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, Literal

from follow.cameras.base import Camera
from follow.errors import ConfigError
from follow.profile import CameraConfig

# name → "module:factory"; each factory takes a CameraConfig and returns a Camera.
BACKENDS: dict[str, str] = {
    "synthetic": "follow.cameras.synthetic:open_synthetic",
    "mcap": "follow.cameras.mcap:open_mcap",
    "bag": "follow.cameras.bag:open_bag_camera",
    "kinect2": "follow.cameras.kinect2:open_kinect2",
    "realsense": "follow.cameras.realsense:open_realsense",
}


def open_camera(config: CameraConfig) -> Camera:
    """Open the camera backend named by ``config.type``."""
    target = BACKENDS.get(config.type)
    if target is None:
        raise ConfigError(f"camera.type {config.type!r} is unknown", f"use one of {', '.join(BACKENDS)}")
    module_name, _, attr = target.partition(":")
    factory: Callable[[CameraConfig], Any] = getattr(importlib.import_module(module_name), attr)
    camera: Camera = factory(config)
    return camera


def recorded_type(path: str) -> Literal["bag", "mcap"]:
    """The camera type that plays ``path``: "bag" for a ROS 1 / ROS 2 bag, else "mcap" (which names what is wrong)."""
    from follow.formats.detect import bag_kind

    return "bag" if bag_kind(path) is not None else "mcap"


__all__ = ["BACKENDS", "Camera", "open_camera", "recorded_type"]
