"""Robot backends behind one protocol, chosen by name (the profile's ``robot.type``); imports are lazy."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from follow.errors import ConfigError
from follow.profile import RobotConfig
from follow.robots.base import Robot, RobotState

# name → "module:factory"; each factory takes a RobotConfig and returns a Robot.
BACKENDS: dict[str, str] = {
    "sim": "follow.robots.sim:open_sim",
    "rtde": "follow.robots.rtde:open_rtde",
}


def open_robot(config: RobotConfig) -> Robot:
    """Open the robot backend named by ``config.type``."""
    target = BACKENDS.get(config.type)
    if target is None:
        raise ConfigError(f"robot.type {config.type!r} is unknown", f"use one of {', '.join(BACKENDS)}")
    module_name, _, attr = target.partition(":")
    factory: Callable[[RobotConfig], Any] = getattr(importlib.import_module(module_name), attr)
    robot: Robot = factory(config)
    return robot


__all__ = ["BACKENDS", "Robot", "RobotState", "open_robot"]
