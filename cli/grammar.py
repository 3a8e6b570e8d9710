"""The command grammar: option strings → profile overrides (``--set`` form). Pure text rules; the profile loader
checks the values again.

``--camera`` and ``--robot`` are checked by click while it parses (:func:`camera_arg`, :func:`robot_arg`: a bad one is
a usage error, exit 2, naming the kinds); the stage options of `follow filter` / `follow view` are checked when the
command runs (a :class:`~follow.errors.ConfigError`, exit 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import typer

from follow.errors import ConfigError

CAMERA_KINDS = ("synthetic", "kinect2", "realsense")
RECORDED_CAMERA_KINDS = ("mcap", "bag")
CAMERA_METAVAR = "synthetic|kinect2|realsense|mcap:FILE|bag:FILE"
ROBOT_METAVAR = "sim|rtde://HOST"


def parse_camera(text: str) -> list[str]:
    """``--camera`` → profile overrides: ``synthetic``, ``kinect2``, ``realsense``, ``mcap:FILE``, ``bag:FILE``."""
    kind, _, rest = text.partition(":")
    if kind in RECORDED_CAMERA_KINDS:
        if not rest:
            raise ConfigError(f"--camera {kind}: needs a file", f"write --camera {kind}:recording.{kind}")
        if not Path(rest).exists():
            raise ConfigError(f"--camera {text}: {rest} does not exist", "give an existing recording")
        return [f"camera.type={kind}", f"camera.path={rest}"]
    if kind in CAMERA_KINDS and not rest:
        return [f"camera.type={kind}"]
    raise ConfigError(f"--camera {text!r} is not a camera", "use synthetic, kinect2, realsense, mcap:FILE or bag:FILE")


def parse_robot(text: str) -> list[str]:
    """``--robot`` → profile overrides: ``sim`` or ``rtde://HOST``."""
    if text == "sim":
        return ["robot.type=sim"]
    if text.startswith("rtde://"):
        from follow.robots.rtde import parse_host

        return ["robot.type=rtde", f"robot.host={parse_host(text)}"]
    raise ConfigError(f"--robot {text!r} is not a robot", "use sim or rtde://HOST (e.g. rtde://192.168.1.10)")


def _checked(parse: Callable[[str], list[str]], text: str) -> str:
    try:
        parse(text)
    except ConfigError as exc:
        raise typer.BadParameter(exc.one_line()) from None
    return text


def camera_arg(text: str) -> str:
    """The ``--camera`` value, checked while click parses it (:func:`parse_camera`)."""
    return _checked(parse_camera, text)


def robot_arg(text: str) -> str:
    """The ``--robot`` value, checked while click parses it (:func:`parse_robot`)."""
    return _checked(parse_robot, text)


def _numbers(option: str, text: str, count: int, example: str) -> list[float]:
    parts = [t for t in text.replace(" ", "").split(",") if t]
    try:
        values = [float(t) for t in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{option} {text!r}: expected {count} number{'s' if count > 1 else ''} separated by commas",
                          f"e.g. {option} {example}, or {option} off")
    return values


def _off(text: str) -> bool:
    return text.strip().lower() == "off"


def stage_overrides(*, voxel: str | None = None, sor: str | None = None, ror: str | None = None,
                    crop: str | None = None, backend: str | None = None, nearest: str | None = None) -> list[str]:
    """Profile overrides for the plain options of `follow filter` / `follow view`.

    ``voxel`` "LEAF_M", ``sor`` "K,STD_MUL", ``ror`` "RADIUS_M,MIN_NEIGHBOURS", ``crop`` "MIN_M,MAX_M"; "off" disables
    a stage. ``backend`` exact|fast, ``nearest`` raw|robust.
    """
    out: list[str] = []
    if voxel is not None:
        if _off(voxel):
            out.append("perception.voxel.enabled=false")
        else:
            (leaf,) = _numbers("--voxel", voxel, 1, "0.01")
            out += ["perception.voxel.enabled=true", f"perception.voxel.leaf_m={leaf!r}"]
    if sor is not None:
        if _off(sor):
            out.append("perception.sor.enabled=false")
        else:
            k, mul = _numbers("--sor", sor, 2, "25,1.0")
            if k != int(k):
                raise ConfigError(f"--sor {sor!r}: k must be a whole number of neighbours", "e.g. --sor 25,1.0")
            out += ["perception.sor.enabled=true", f"perception.sor.k={int(k)}", f"perception.sor.std_mul={mul!r}"]
    if ror is not None:
        if _off(ror):
            out.append("perception.ror.enabled=false")
        else:
            r, m = _numbers("--ror", ror, 2, "0.02,14")
            if m != int(m):
                raise ConfigError(f"--ror {ror!r}: the neighbour count must be a whole number", "e.g. --ror 0.02,14")
            out += ["perception.ror.enabled=true", f"perception.ror.radius_m={r!r}",
                    f"perception.ror.min_neighbors={int(m)}"]
    if crop is not None:
        if _off(crop):
            out.append("perception.crop.enabled=false")
        else:
            lo, hi = _numbers("--crop", crop, 2, "0.5,1.85")
            out += ["perception.crop.enabled=true", f"perception.crop.min_depth_m={lo!r}",
                    f"perception.crop.max_depth_m={hi!r}"]
    if backend is not None:
        out.append(f"perception.backend={backend}")
    if nearest is not None:
        out.append(f"perception.nearest.method={nearest}")
    return out
