"""PCD reading and writing: every data format, organized and unorganized, NaN kept, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.errors import RecordingError
from follow.formats.pcd import read_pcd, write_pcd


def cloud(organized: bool) -> np.ndarray:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(6, 5, 3)).astype(np.float32)
    pts[1, 2] = np.nan
    return pts if organized else pts.reshape(-1, 3)


@pytest.mark.parametrize("fmt", ["ascii", "binary", "binary_compressed"])
@pytest.mark.parametrize("organized", [True, False])
def test_round_trip(tmp_path: Path, fmt: str, organized: bool) -> None:
    pts = cloud(organized)
    path = tmp_path / "c.pcd"
    write_pcd(path, pts, data_format=fmt)
    back = read_pcd(path)
    assert back.data_format == fmt and back.organized == organized
    assert (back.width, back.height) == ((5, 6) if organized else (30, 1))
    np.testing.assert_array_equal(back.xyz(), pts)


def test_reads_a_real_lzf_stream_with_back_references(tmp_path: Path) -> None:
    # hand-made LZF: literal "abc", then a back reference of length 6 at distance 3 → "abcabcabc"
    raw = np.array([2, ord("a"), ord("b"), ord("c"), (4 << 5) | 0, 2], np.uint8).tobytes()
    head = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE U U U\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
    path = tmp_path / "z.pcd"
    # 12 bytes uncompressed: append a literal run of the 3 trailing zero bytes
    comp = raw + bytes([2, 0, 0, 0])
    path.write_bytes(head + b"DATA binary_compressed\n" + np.array([len(comp), 12], "<u4").tobytes() + comp)
    got = read_pcd(path)
    # binary_compressed is field-major: x = bytes 0..3, y = 4..7, z = 8..11 of "abcabcabc\0\0\0"
    assert int(got.fields["x"][0]) == int.from_bytes(b"abca", "little")
    assert int(got.fields["y"][0]) == int.from_bytes(b"bcab", "little")
    assert int(got.fields["z"][0]) == int.from_bytes(b"c\0\0\0", "little")


def test_extra_fields_are_kept(tmp_path: Path) -> None:
    path = tmp_path / "n.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\n"
                    "HEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3 7\nnan 5 6 9\n")
    got = read_pcd(path)
    assert got.fields["intensity"].tolist() == [7, 9] and got.fields["intensity"].dtype == np.uint16
    np.testing.assert_array_equal(got.xyz(), np.array([[1, 2, 3], [np.nan, 5, 6]], np.float32))


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"hello world\n", "not a PCD"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n\0\0",
         "truncated"),
        (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 2\nDATA ascii\n", "POINTS"),
        (b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n", "x y z"),
    ],
)
def test_bad_files_raise_recording_errors(tmp_path: Path, content: bytes, words: str) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=words):
        read_pcd(path).xyz()


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"nope\.pcd"):
        read_pcd(tmp_path / "nope.pcd")
