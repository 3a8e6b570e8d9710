"""RVL and the compressedDepth / png CompressedImage forms (follow.formats.depth_codecs), and the CDR that rosmsg writes
directly (byte-identical to rosbags' serialiser)."""

from __future__ import annotations

import io
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from follow.cameras.synthetic import render_frame
from follow.formats import depth_codecs as dc
from follow.formats import rosmsg
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig


# ---------------------------------------------------------------- an independent reference, written from the spec
def _reference_rvl(pixels: list[int]) -> bytes:
    """RVL by the letter of the format, one nibble at a time (no tables, no accumulators)."""
    nibbles: list[int] = []

    def vle(value: int) -> None:
        while True:
            nibble, value = value & 7, value >> 3
            nibbles.append(nibble | (8 if value else 0))
            if not value:
                return

    previous, i, n = 0, 0, len(pixels)
    while i < n:
        zeros = 0
        while i < n and pixels[i] == 0:
            zeros, i = zeros + 1, i + 1
        vle(zeros)
        run = []
        while i < n and pixels[i] != 0:
            run.append(pixels[i])
            i += 1
        vle(len(run))
        for value in run:
            delta = value - previous
            vle(2 * delta if delta >= 0 else -2 * delta - 1)
            previous = value
    nibbles += [0] * (-len(nibbles) % 8)  # the last word left-aligned
    words = [sum(nib << (28 - 4 * j) for j, nib in enumerate(nibbles[k:k + 8])) for k in range(0, len(nibbles), 8)]
    return struct.pack(f"<{len(words)}I", *words)


def _rvl(pixels: list[list[int]]) -> bytes:
    return dc.rvl_encode(np.array(pixels, dtype=np.uint16)).tobytes()


# ---------------------------------------------------------------- hand-computed byte vectors
@pytest.mark.parametrize(("pixels", "expected"), [
    # zeros=1 → nibble 1; non-zeros=0 → 0; one word 0x10000000, stored little-endian
    ([[0]], bytes.fromhex("00000010")),
    # zeros=0, non-zeros=1, zigzag(5)=10 = 0b001_010 → nibbles 0xA (2 | more), 0x1 → 0x01A10000
    ([[5]], bytes.fromhex("0000a101")),
    # zeros=1, non-zeros=2, zigzag(3−0)=6, zigzag(1−3)=zigzag(−2)=3 → 0x12630000
    ([[0, 3, 1]], bytes.fromhex("00006312")),
    # zigzag(10)=20 → 0xC, 0x2; zigzag(9−10)=zigzag(−1)=1 → nibbles 0,2,C,2,1 → 0x02C21000
    ([[10, 9]], bytes.fromhex("0010c202")),
    # eight zeros: 8 = 0b001_000 → 0x8, 0x1; then 0 non-zeros → 0x81000000
    ([[0] * 8], bytes.fromhex("00000081")),
    # zigzag(65535)=131070 → 6 nibbles E,F,F,F,F,3: with the two counts exactly one word 0x01EFFFF3
    ([[65535]], bytes.fromhex("f3ffef01")),
    # … and a trailing zero run spills into a second, left-aligned word 0x10000000
    ([[65535, 0]], bytes.fromhex("f3ffef01" "00000010")),
    # two rows are one row-major stream: zeros 0, non-zeros 2, zigzag(1)=2, zigzag(1−1)=0 → 0x02200000
    ([[1], [1]], bytes.fromhex("00002002")),
])
def test_rvl_bytes_match_hand_computed_vectors(pixels: list[list[int]], expected: bytes) -> None:
    assert _rvl(pixels) == expected
    assert _reference_rvl([p for row in pixels for p in row]) == expected
    back = dc.rvl_decode(expected, len(pixels[0]), len(pixels))
    np.testing.assert_array_equal(back, np.array(pixels, dtype=np.uint16))


def test_compressed_depth_payload_has_rosss_header_and_size_fields() -> None:
    depth = np.array([[0, 3, 1], [7, 7, 0]], dtype=np.uint16)
    payload = dc.compressed_depth_rvl(depth).tobytes()
    fmt, a, b, cols, rows = struct.unpack("<iffII", payload[:20])
    assert (fmt, a, b, cols, rows) == (dc.INV_DEPTH, 0.0, 0.0, 3, 2)
    assert payload[20:] == _reference_rvl([0, 3, 1, 7, 7, 0])
    back, unit = dc.decode_compressed_depth(dc.RVL_FORMAT_16UC1, payload, rosmsg.png16_pixels)
    np.testing.assert_array_equal(back, depth)
    assert unit == 0.001 and back.dtype == np.uint16


# ---------------------------------------------------------------- round trips
def _thesis_frames() -> list[DepthFrame]:
    cam = CameraConfig(scenario="thesis-xyz")
    return [render_frame(cam, t) for t in (0.0, 3.3, 7.1)]


def test_rvl_round_trips_synthetic_kinect_frames_bit_for_bit() -> None:
    for frame in _thesis_frames():
        depth = frame.depth.astype(np.uint16)
        stream = dc.rvl_encode(depth)
        assert stream.nbytes < depth.nbytes / 2.5  # RVL's ≈3× on Kinect-like depth
        np.testing.assert_array_equal(dc.rvl_decode(stream, 512, 424), depth)
    # the first rows against the letter-of-the-spec reference (the whole frame is slow in pure Python)
    top = _thesis_frames()[1].depth[:24].astype(np.uint16)
    assert dc.rvl_encode(top).tobytes() == _reference_rvl(top.reshape(-1).tolist())


def test_rvl_round_trips_dropouts_all_zero_single_pixels_and_big_deltas() -> None:
    rng = np.random.default_rng(7)
    frame = _thesis_frames()[0].depth.astype(np.uint16)
    holes = frame.copy()
    holes[rng.random(holes.shape) < 0.3] = 0  # heavy dropouts
    holes[100:180, :] = 0  # a band of lost rows
    cases = {
        "dropouts": holes,
        "all zero": np.zeros((424, 512), np.uint16),
        "all max": np.full((5, 9), 65535, np.uint16),
        "1x1 zero": np.zeros((1, 1), np.uint16),
        "1x1 max": np.full((1, 1), 65535, np.uint16),
        "alternating 1/65535": np.tile(np.array([1, 65535], np.uint16), (7, 13)),
        "zero/max checker": (np.indices((9, 11)).sum(axis=0) % 2 * 65535).astype(np.uint16),
        "odd 3x7": rng.integers(0, 65536, (3, 7)).astype(np.uint16),
        "column 1000x1": rng.integers(0, 4, (1000, 1)).astype(np.uint16),
        "row 1x1001": rng.integers(0, 70000, (1, 1001)).clip(0, 65535).astype(np.uint16),
    }
    for name, depth in cases.items():
        stream = dc.rvl_encode(depth)
        assert stream.nbytes % 4 == 0, name
        back = dc.rvl_decode(stream, depth.shape[1], depth.shape[0])
        np.testing.assert_array_equal(back, depth, err_msg=name)
        if depth.size <= 20_000:
            assert stream.tobytes() == _reference_rvl(depth.reshape(-1).tolist()), name


def test_rvl_worst_case_deltas_fit_the_buffer() -> None:
    depth = np.tile(np.array([1, 65535], np.uint16), (424, 256))  # every value 6 nibbles
    stream = dc.rvl_encode(depth)
    assert stream.nbytes == pytest.approx(3 * depth.size, rel=0.01)
    np.testing.assert_array_equal(dc.rvl_decode(stream, 512, 424), depth)


def test_rvl_run_counts_longer_than_eight_nibbles() -> None:
    n = (1 << 24) + 3  # 9-nibble run count
    depth = np.zeros((1, n), np.uint16)
    depth[0, -1] = 1234
    stream = dc.rvl_encode(depth)
    assert stream.nbytes == 8  # zeros (9 nibbles), non-zeros 1, value 4 nibbles: 15 nibbles → 2 words
    back = dc.rvl_decode(stream, n, 1)
    assert back[0, -1] == 1234 and not back[0, :-1].any()


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.floats(0.0, 1.0), st.sampled_from([3, 300, 65536]),
       st.integers(0, 2**32 - 1))
def test_rvl_matches_the_reference_on_random_images(h: int, w: int, zero_share: float, span: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.integers(0, span, (h, w)).astype(np.uint16)
    depth[rng.random((h, w)) < zero_share] = 0
    stream = dc.rvl_encode(depth).tobytes()
    assert stream == _reference_rvl(depth.reshape(-1).tolist())
    np.testing.assert_array_equal(dc.rvl_decode(stream, w, h), depth)


def test_rvl_refuses_non_uint16_or_non_2d() -> None:
    with pytest.raises(ValueError, match="uint16"):
        dc.rvl_encode(np.zeros((2, 2), np.int32))
    with pytest.raises(ValueError, match="2-D"):
        dc.rvl_encode(np.zeros(4, np.uint16))


# ---------------------------------------------------------------- corrupt payloads
def _payload(depth: np.ndarray) -> bytes:
    return dc.compressed_depth_rvl(depth.astype(np.uint16)).tobytes()


def _decode(data: bytes, fmt: str = dc.RVL_FORMAT_16UC1) -> Any:
    return dc.decode_compressed_depth(fmt, data, rosmsg.png16_pixels)


def test_truncated_and_corrupt_rvl_payloads_raise_value_error_with_the_reason() -> None:
    good = _payload(_thesis_frames()[0].depth)
    assert _decode(good)[0].shape == (424, 512)
    with pytest.raises(ValueError, match="truncated"):
        _decode(good[: len(good) // 2])
    with pytest.raises(ValueError, match="truncated"):
        _decode(good[:24])
    with pytest.raises(ValueError, match="no image after its 12-byte header"):
        _decode(good[:12])
    with pytest.raises(ValueError, match="too short for its size fields"):
        _decode(good[:16])
    huge = good[:12] + struct.pack("<II", 100_000, 100_000) + good[20:]
    with pytest.raises(ValueError, match="implausibly large"):
        _decode(huge)
    empty = good[:12] + struct.pack("<II", 0, 424) + good[20:]
    with pytest.raises(ValueError, match="empty"):
        _decode(empty)
    too_long = good[:20] + b"\xff" * 64  # only continuation nibbles
    with pytest.raises(ValueError, match="longer than 10 nibbles"):
        _decode(too_long)
    run = good[:12] + struct.pack("<II", 2, 1) + struct.pack("<I", 0x70000000)  # 7 zeros in a 2-pixel image
    with pytest.raises(ValueError, match="longer than the image"):
        _decode(run)
    size = good[:12] + struct.pack("<II", 2, 1)
    assert _decode(size + struct.pack("<I", 0x02630000))[0].tolist() == [[3, 1]]  # 0, 2, +3, −2: valid
    with pytest.raises(ValueError, match="outside 1…65535"):
        _decode(size + struct.pack("<I", 0x02250000))  # 0, 2, +1, then zigzag 5 = −3: pixel −2
    rng = np.random.default_rng(3)
    for _ in range(200):  # random garbage: a ValueError or an image, never anything else
        junk = good[:20] + rng.integers(0, 256, rng.integers(0, 400)).astype(np.uint8).tobytes()
        try:
            out, _ = _decode(junk)
        except ValueError:
            continue
        assert out.shape == (424, 512)


# ---------------------------------------------------------------- formats
@pytest.mark.parametrize(("fmt", "encoding", "codec", "header"), [
    ("16UC1; compressedDepth rvl", "16UC1", "rvl", True),
    ("16UC1; compressedDepth png", "16UC1", "png", True),
    ("16UC1; compressedDepth", "16UC1", "png", True),
    ("16UC1", "16UC1", "png", True),
    ("32FC1; compressedDepth rvl", "32FC1", "rvl", True),
    ("32FC1; compressedDepth", "32FC1", "png", True),
    ("png", "16UC1", "png", False),
    ("16UC1; png compressed", "16UC1", "png", False),
    ("mono16; png compressed mono16", "16UC1", "png", False),
])
def test_formats_are_parsed(fmt: str, encoding: str, codec: str, header: bool) -> None:
    assert dc.parse_format(fmt) == dc.CompressedDepthFormat(encoding, codec, header)


@pytest.mark.parametrize(("fmt", "why"), [
    ("bgr8; jpeg compressed bgr8", "not a lossless depth format"),
    ("jpeg", "not a lossless depth format"),
    ("16UC1; compressedDepth zip", "unsupported compressedDepth codec 'zip'"),
    ("bgr8; compressedDepth rvl", "is not depth"),
    ("rgb8; png compressed", "is not depth"),
])
def test_other_formats_are_refused_clearly(fmt: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        dc.parse_format(fmt)


def _png_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def test_compressed_depth_png_and_plain_png_decode_exactly() -> None:
    depth = _thesis_frames()[2].depth.astype(np.uint16)
    depth[0, :4] = (0, 1, 65535, 32768)
    png = _png_bytes(depth)
    header = struct.pack("<iff", dc.INV_DEPTH, 0.0, 0.0)
    for fmt, data in (("16UC1; compressedDepth png", header + png), ("16UC1; compressedDepth", header + png),
                      ("png", png), ("16UC1; png compressed", png)):
        back, unit = _decode(data, fmt)
        assert back.dtype == np.uint16 and unit == 0.001, fmt
        np.testing.assert_array_equal(back, depth, err_msg=fmt)


def test_png_that_is_not_16_bit_grey_is_refused() -> None:
    header = struct.pack("<iff", 0, 0.0, 0.0)
    with pytest.raises(ValueError, match="not 16-bit grey"):
        _decode(header + _png_bytes(np.zeros((4, 4), np.uint8)), "16UC1; compressedDepth png")
    with pytest.raises(ValueError, match="not 16-bit grey"):
        _decode(_png_bytes(np.zeros((4, 4, 3), np.uint8)), "png")
    with pytest.raises(ValueError, match="not a PNG"):
        _decode(header + b"GIF89a" + b"\x00" * 20, "16UC1; compressedDepth png")
    with pytest.raises(ValueError, match="cannot be decoded"):
        _decode(_png_bytes(np.ones((40, 40), np.uint16))[:60], "png")


def test_32fc1_compressed_depth_is_rosss_inverse_depth_dequantisation() -> None:
    # what compressed_depth_image_transport writes for 32FC1: v = A / z + B (truncated to uint16), 0 beyond max
    z0, z_max = np.float32(100.0), np.float32(10.0)  # the publisher's defaults (depth_quantization, depth_max)
    a = np.float32(z0 * (z0 + np.float32(1.0)))
    b = np.float32(np.float32(1.0) - a / z_max)
    z = np.array([[0.5, 1.0, 2.5], [4.0, 12.0, 0.8]], np.float32)
    v = np.where(z < z_max, a / z + b, 0).astype(np.uint16)
    stream = dc.rvl_encode(v).tobytes()
    data = struct.pack("<iffII", dc.INV_DEPTH, float(a), float(b), 3, 2) + stream
    back, unit = _decode(data, "32FC1; compressedDepth rvl")
    assert unit == 1.0 and back.dtype == np.float32
    expected = np.where(v > 0, a / (v.astype(np.float32) - b), np.nan).astype(np.float32)
    np.testing.assert_array_equal(back, expected)
    assert np.isnan(back[1, 1]) and np.allclose(back[v > 0], z[v > 0], rtol=0.01)
    with pytest.raises(ValueError, match="quantisation header"):
        _decode(_png_bytes(v), "32FC1; png compressed")


# ---------------------------------------------------------------- CDR written directly = rosbags' CDR
def _frames_for_cdr() -> list[DepthFrame]:
    base = _thesis_frames()[0]
    rng = np.random.default_rng(1)
    out = [base]
    for k, frame_id in enumerate(("", "a", "ab", "abc", "abcd", "kinect2_ir_optical_frame")):
        h, w = 3 + k, 5 + 2 * k
        info = CameraInfo(w, h, 100.0, 100.0, w / 2, h / 2, frame_id=frame_id)
        out.append(DepthFrame(1.5 + k * 0.1234567, rng.integers(0, 65535, (h, w)).astype(np.uint16), 0.001, info))
        out.append(DepthFrame(17.0 + k, rng.random((h, w)).astype(np.float32) * 4, 1.0, info))
        out.append(DepthFrame(2.0 + k, rng.integers(0, 9000, (h, w)).astype(np.uint16), 0.000125, info))
    return out


def test_image_cdr_is_byte_identical_to_rosbags() -> None:
    for frame in _frames_for_cdr():
        ours = rosmsg.join_parts(rosmsg.image_cdr_parts(frame))
        theirs = rosmsg.serialize(rosmsg.image_msg(frame), rosmsg.IMAGE)
        assert ours == theirs, (frame.info.frame_id, frame.depth.dtype)
        back, unit = rosmsg.depth_from_image(rosmsg.deserialize(ours, rosmsg.IMAGE))
        assert back.shape == frame.depth.shape and unit == (0.001 if frame.depth.dtype == np.uint16 else 1.0)


def test_compressed_image_cdr_is_byte_identical_to_rosbags() -> None:
    t = rosmsg.typestore().types
    for k, (frame_id, fmt) in enumerate([("", "png"), ("a", "16UC1; compressedDepth rvl"), ("ab", "x"),
                                         ("abc", ""), ("kinect2_ir_optical_frame", "16UC1; png compressed")]):
        for n in range(0, 9):
            data = np.arange(n, dtype=np.uint8) + k
            stamp = 1_528_000_000.0 + k * 0.37 + n
            ours = rosmsg.join_parts(rosmsg.compressed_image_cdr_parts(stamp, frame_id, fmt, data))
            msg = t[rosmsg.COMPRESSED_IMAGE](header=rosmsg._header(stamp, frame_id), format=fmt, data=data)
            assert ours == rosmsg.serialize(msg, rosmsg.COMPRESSED_IMAGE), (frame_id, fmt, n)


def test_rvl_message_is_a_valid_compressed_image_that_decodes_to_the_frame() -> None:
    frame = _thesis_frames()[1]
    data = rosmsg.join_parts(rosmsg.compressed_depth_rvl_parts(frame))
    msg = rosmsg.deserialize(data, rosmsg.COMPRESSED_IMAGE)
    assert msg.format == "16UC1; compressedDepth rvl" and msg.header.frame_id == frame.info.frame_id
    assert rosmsg.stamp_of(msg) == pytest.approx(frame.stamp_s, abs=1e-9)
    t = rosmsg.typestore().types
    same = t[rosmsg.COMPRESSED_IMAGE](header=msg.header, format=msg.format, data=msg.data)
    assert rosmsg.serialize(same, rosmsg.COMPRESSED_IMAGE) == data
    depth, unit = rosmsg.depth_from_compressed(msg)
    np.testing.assert_array_equal(depth, frame.depth)
    assert unit == 0.001
    with pytest.raises(ValueError, match="float metres"):
        rosmsg.compressed_depth_rvl_parts(DepthFrame(0.0, frame.depth.astype(np.float32) * 1e-3, 1.0, frame.info))


def test_camera_info_cdr_is_byte_identical_to_rosbags() -> None:
    for frame in _frames_for_cdr()[:8]:
        for stamp in (0.0, frame.stamp_s, 1_528_000_000.123456789):
            ours = rosmsg.camera_info_cdr(frame.info, stamp)
            assert ours == rosmsg.serialize(rosmsg.camera_info_msg(frame.info, stamp), rosmsg.CAMERA_INFO)
