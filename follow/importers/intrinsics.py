"""Intrinsics given on the command line or in a file (JSON, or the XML of PCL's image grabber): the one type
`follow import`, `follow filter` and `follow view` take them as."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from follow.errors import ConfigError
from follow.frames import CameraInfo


@dataclass(frozen=True)
class Intrinsics:
    """Partly known pinhole parameters (pixels) and depth unit (metres per count); None = not given.

    ``fy`` defaults to ``fx``; the depth unit defaults to 1.0 for float images (metres) and to the source's count
    (0.001, millimetres, unless said otherwise) for integer ones (:meth:`unit_for`).
    """

    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    width: int | None = None
    height: int | None = None
    depth_unit_m: float | None = None

    def overridden_by(self, other: Intrinsics) -> Intrinsics:
        """These values with every value ``other`` gives replacing them."""
        given = {k: v for k, v in other.__dict__.items() if v is not None}
        return replace(self, **given)

    @property
    def complete(self) -> bool:
        """True when fx, cx and cy are known (fy defaults to fx)."""
        return self.fx is not None and self.cx is not None and self.cy is not None

    @property
    def empty(self) -> bool:
        """True when nothing at all is given."""
        return all(getattr(self, f.name) is None for f in fields(self))

    def filled_from(self, info: CameraInfo) -> Intrinsics:
        """These values with each missing one of fx, fy, cx, cy taken from ``info`` (``fy``: ``fx`` when only that
        is given), e.g. the Kinect v2 defaults for a 512×424 frame."""
        fy = self.fy if self.fy is not None else (self.fx if self.fx is not None else info.fy)
        return replace(self, fx=info.fx if self.fx is None else self.fx, fy=fy, cx=info.cx if self.cx is None else self.cx,
                       cy=info.cy if self.cy is None else self.cy)

    def camera_info(self, width: int, height: int, frame_id: str, source: str) -> CameraInfo:
        """CameraInfo for an image of ``width`` × ``height`` pixels; a ConfigError when fx, cx or cy is missing."""
        if self.fx is None or self.cx is None or self.cy is None:
            missing = [n for n in ("fx", "cx", "cy") if getattr(self, n) is None]
            raise ConfigError(f"{source} is {width}×{height} and needs intrinsics ({', '.join(missing)} not given)",
                              "pass --fx --fy --cx --cy (pixels) or --intrinsics FILE (.json or PCL grabber .xml)")
        if self.width is not None and self.height is not None and (self.width, self.height) != (width, height):
            raise ConfigError(f"the intrinsics are for {self.width}×{self.height} images but {source} is "
                              f"{width}×{height}", "give the intrinsics of this camera mode")
        fy = self.fy if self.fy is not None else self.fx
        if not (self.fx > 0 and fy > 0 and math.isfinite(self.fx) and math.isfinite(fy)):
            raise ConfigError(f"focal lengths must be positive (fx {self.fx}, fy {fy})", "check --fx / --fy")
        return CameraInfo(width=width, height=height, fx=float(self.fx), fy=float(fy), cx=float(self.cx),
                          cy=float(self.cy), frame_id=frame_id)

    def unit_for(self, depth: np.ndarray, counts_unit_m: float = 0.001) -> float:
        """The depth unit (m per count) of an image of ``depth``'s type: the one given, else 1.0 for float images
        (metres) and ``counts_unit_m`` for integer ones; a ConfigError when the given one is not a positive number."""
        if self.depth_unit_m is not None:
            if not (self.depth_unit_m > 0 and math.isfinite(self.depth_unit_m)):
                raise ConfigError(f"--depth-unit must be a positive number of metres per count, got "
                                  f"{self.depth_unit_m}", "e.g. --depth-unit 0.001 for millimetres")
            return float(self.depth_unit_m)
        return 1.0 if depth.dtype.kind == "f" else counts_unit_m


def _num(value: Any, key: str, path: Path) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: {key} is {value!r}, not a number", "fix the intrinsics file") from None


def _from_json(path: Path, data: Any) -> Intrinsics:
    if isinstance(data, dict) and isinstance(data.get("intrinsics"), dict):
        data = {**data, **data["intrinsics"]}
    if not isinstance(data, dict):
        raise ConfigError(f"{path} does not hold a JSON object", 'write e.g. {"fx": 525, "fy": 525, "cx": 320, "cy": 240}')
    k = data.get("k", data.get("K", data.get("camera_matrix")))
    out = Intrinsics()
    if k is not None:
        flat = [v for row in k for v in row] if k and isinstance(k[0], list) else list(k)
        if len(flat) != 9:
            raise ConfigError(f"{path}: the camera matrix has {len(flat)} values, not 9", "give K as 9 numbers")
        out = Intrinsics(fx=_num(flat[0], "K[0]", path), fy=_num(flat[4], "K[4]", path), cx=_num(flat[2], "K[2]", path),
                         cy=_num(flat[5], "K[5]", path))
    values = {key: _num(data[key], key, path) for key in ("fx", "fy", "cx", "cy") if key in data}
    ints = {key: int(_num(data[key], key, path)) for key in ("width", "height") if key in data}
    unit_key = next((key for key in ("depth_unit_m", "depth_scale") if key in data), None)
    unit = _num(data[unit_key], unit_key, path) if unit_key else None
    out = out.overridden_by(Intrinsics(fx=values.get("fx"), fy=values.get("fy"), cx=values.get("cx"),
                                       cy=values.get("cy"), width=ints.get("width"), height=ints.get("height"),
                                       depth_unit_m=unit))
    if not out.complete:
        raise ConfigError(f"{path} gives no complete intrinsics (need fx, cx, cy or K)",
                          'write e.g. {"fx": 525, "fy": 525, "cx": 320, "cy": 240, "depth_unit_m": 0.001}')
    return out


def _from_grabber_xml(path: Path, text: str) -> Intrinsics:
    """PCL's image grabber sidecar: ``<depth><focal_length_x>…<z_multiplication_factor>`` (two top-level elements)."""
    body = text.split("?>", 1)[1] if text.lstrip().startswith("<?xml") else text
    try:
        root = ET.fromstring(f"<root>{body}</root>")
    except ET.ParseError as exc:
        raise ConfigError(f"{path} is not readable XML ({exc})", "give a PCL grabber .xml or a .json file") from None
    depth = root.find("depth")
    if depth is None:
        raise ConfigError(f"{path} has no <depth> element", "give the PCL grabber .xml that belongs to the depth images")

    def get(tag: str) -> float | None:
        node = depth.find(tag)
        return _num(node.text, tag, path) if node is not None and node.text else None

    out = Intrinsics(fx=get("focal_length_x"), fy=get("focal_length_y"), cx=get("principal_point_x"),
                     cy=get("principal_point_y"), depth_unit_m=get("z_multiplication_factor"))
    if not out.complete:
        raise ConfigError(f"{path} lacks focal_length_x / principal_point_x / principal_point_y", "fix the file")
    return out


def load_intrinsics(path: str | Path) -> Intrinsics:
    """Intrinsics from a JSON file (fx, fy, cx, cy | K; optional width, height, depth_unit_m) or a grabber XML."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read intrinsics file {p} ({exc})", "check the --intrinsics path") from None
    if p.suffix.lower() == ".xml" or text.lstrip().startswith("<"):
        return _from_grabber_xml(p, text)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{p} is not valid JSON ({exc})", "give a .json or a PCL grabber .xml file") from None
    return _from_json(p, data)
