"""Intrinsics files (JSON forms, PCL grabber XML), overrides, and the errors for missing values."""

from __future__ import annotations

from pathlib import Path

import pytest

from follow.errors import ConfigError
from follow.importers.intrinsics import Intrinsics, load_intrinsics

GRABBER_XML = """<?xml version="1.0" encoding="utf-8"?>
<rgb><focal_length_x>1</focal_length_x><focal_length_y>1</focal_length_y>
<principal_point_x>1</principal_point_x><principal_point_y>1</principal_point_y></rgb>
<depth><focal_length_x>525</focal_length_x><focal_length_y>526</focal_length_y>
<principal_point_x>320</principal_point_x><principal_point_y>240</principal_point_y>
<z_multiplication_factor>0.001</z_multiplication_factor></depth>
"""


def test_grabber_xml_reads_the_depth_section(tmp_path: Path) -> None:
    p = tmp_path / "frame.xml"
    p.write_text(GRABBER_XML)
    intr = load_intrinsics(p)
    assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.depth_unit_m) == (525, 526, 320, 240, 0.001)


@pytest.mark.parametrize("text", [
    '{"fx": 476.007, "cx": 313.683, "cy": 242.755, "depth_unit_m": 0.000125}',
    '{"K": [476.007, 0, 313.683, 0, 476.007, 242.755, 0, 0, 1], "depth_scale": 0.000125}',
    '{"intrinsics": {"camera_matrix": [[476.007, 0, 313.683], [0, 476.007, 242.755], [0, 0, 1]]}, '
    '"depth_unit_m": 0.000125}',
])
def test_json_forms(tmp_path: Path, text: str) -> None:
    p = tmp_path / "i.json"
    p.write_text(text)
    info = load_intrinsics(p).camera_info(640, 480, "cam", "src")
    assert (info.fx, info.fy, info.cx, info.cy) == pytest.approx((476.007, 476.007, 313.683, 242.755))
    assert load_intrinsics(p).depth_unit_m == pytest.approx(0.000125)


def test_options_override_the_file_and_missing_values_are_named() -> None:
    merged = Intrinsics(fx=500, cx=1, cy=2).overridden_by(Intrinsics(cx=300))
    assert (merged.fx, merged.cx, merged.cy) == (500, 300, 2)
    with pytest.raises(ConfigError, match=r"cx, cy not given.*--fx --fy --cx --cy"):
        Intrinsics(fx=500).camera_info(640, 480, "cam", "seq")
    with pytest.raises(ConfigError, match="are for 320×240 images"):
        Intrinsics(fx=1, cx=1, cy=1, width=320, height=240).camera_info(640, 480, "cam", "seq")


@pytest.mark.parametrize(("text", "match"), [("{not json", "not valid JSON"), ('{"fx": 1}', "no complete"),
                                             ('{"fx": "a", "cx": 1, "cy": 1}', "not a number"),
                                             ("<depth><focal_length_x>1</focal_length_x></depth>", "lacks")])
def test_bad_files_are_config_errors(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / ("i.xml" if text.startswith("<") else "i.json")
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_intrinsics(p)
