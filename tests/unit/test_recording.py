"""MCAP recorder and readers: round trip, metadata, truncation, corruption."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.errors import RecordingError
from follow.formats.mcap_reader import index_mcap, iter_messages, open_recording
from follow.formats.mcap_recorder import McapRecorder, session_metadata
from follow.frames import CameraInfo, DepthFrame

INFO = CameraInfo.kinect2_sd()


def _frames(n: int, seed: int = 0) -> list[DepthFrame]:
    rng = np.random.default_rng(seed)
    return [DepthFrame(k / 30.0, rng.integers(500, 4000, (INFO.height, INFO.width)).astype(np.uint16), 0.001, INFO,
                       index=k) for k in range(n)]


def _write(path: Path, frames: list[DepthFrame], chunk_size: int = 4 << 20) -> None:
    with McapRecorder(path, metadata=session_metadata("recording", "name: test\n"), chunk_size=chunk_size) as rec:
        for f in frames:
            rec.write_depth(f, "/kinect2/sd/image_depth_rect", "/kinect2/sd/camera_info")


def test_round_trip_is_exact(tmp_path: Path) -> None:
    frames = _frames(5)
    path = tmp_path / "r.mcap"
    _write(path, frames)
    reader = open_recording(path)
    assert reader.info == INFO
    got = list(reader.frames())
    assert len(got) == 5
    for a, b in zip(frames, got, strict=True):
        assert b.stamp_s == pytest.approx(a.stamp_s, abs=1e-9)
        assert np.array_equal(a.depth, b.depth)
        assert b.depth_unit_m == 0.001
    md = index_mcap(path).metadata
    assert md["follow"]["kind"] == "recording" and md["follow.profile"]["yaml"] == "name: test\n"


def test_float_depth_round_trip(tmp_path: Path) -> None:
    depth = np.full((INFO.height, INFO.width), 1.25, np.float32)
    depth[0, 0] = np.nan
    path = tmp_path / "f.mcap"
    with McapRecorder(path) as rec:
        rec.write_depth(DepthFrame(0.5, depth, 1.0, INFO), "/d/image", "/d/camera_info")
    (frame,) = open_recording(path).frames()
    assert frame.depth.dtype == np.float32 and frame.depth[1, 1] == pytest.approx(1.25)
    assert np.isnan(frame.depth_m()[0, 0])


def test_truncated_file_reads_complete_chunks(tmp_path: Path) -> None:
    frames = _frames(12)
    path = tmp_path / "t.mcap"
    _write(path, frames, chunk_size=1 << 20)  # about two frames per chunk
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    index = index_mcap(cut)
    assert index.truncated
    got = list(open_recording(cut).frames())
    assert 4 <= len(got) < 12
    for a, b in zip(frames, got, strict=False):
        assert np.array_equal(a.depth, b.depth)


def test_not_an_mcap_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not mcap at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        open_recording(bad)
    with pytest.raises(RecordingError, match="does not exist"):
        index_mcap(tmp_path / "missing.mcap")


def test_bit_flip_in_a_chunk_skips_it(tmp_path: Path) -> None:
    frames = _frames(12)
    path = tmp_path / "b.mcap"
    _write(path, frames, chunk_size=1 << 20)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    got = list(iter_messages(flipped, {"/kinect2/sd/image_depth_rect"}))
    assert len(got) < 12  # the damaged chunk fails its CRC; what precedes it is intact


def test_refuses_overwrite_without_force(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(RecordingError, match="--force"):
        McapRecorder(path)
    assert path.read_bytes() == b"keep me"
    McapRecorder(path, force=True).close()
    assert path.read_bytes()[:8] == b"\x89MCAP0\r\n"
