"""Camera backends behind one protocol, chosen by name (the profile's ``camera.type``); imports are lazy."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from follow.cameras.base import Camera
from follow.errors import ConfigError
from follow.profile import CameraConfig

# name → "module:factory"; each factory takes a CameraConfig and returns a Camera.
BACKENDS: dict[str, str] = {
    "synthetic": "follow.cameras.synthetic:open_synthetic",
    "mcap": "follow.cameras.mcap:open_mcap",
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


__all__ = ["BACKENDS", "Camera", "open_camera"]
