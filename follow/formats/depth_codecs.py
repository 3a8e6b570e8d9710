"""Lossless depth codecs of ROS's ``compressed_depth_image_transport``: RVL (encode + decode), and the decoding of
the other ``sensor_msgs/CompressedImage`` depth forms found in foreign bags.

RVL (A. D. Wilson, "Fast Lossless Depth Image Compression", ISS 2017) codes a uint16 image in row-major order as
alternating runs: the count of zero pixels, the count of the non-zero pixels that follow, then each of those as the
zigzag-coded difference from the previous non-zero pixel (the first one from 0). Every number is a variable-length
code of 4-bit nibbles, 3 payload bits (low bits first) and a continuation bit (``0x8``: more nibbles follow).
Nibbles fill 32-bit words from the most significant end; a partial last word is left-aligned; words are stored
little-endian (as ROS writes them on every platform it runs on).

The ``CompressedImage.data`` of ``format = "16UC1; compressedDepth rvl"`` is a 12-byte config header (int32 format
enum, 0 = inverse depth; float32 ``depthParam[2]``; little-endian), then uint32 cols, uint32 rows, then the RVL
words. ``"<enc>; compressedDepth png"`` (and the older ``"<enc>; compressedDepth"`` and bare ``"<enc>"``) put a
16-bit PNG after the same 12-byte header. For ``32FC1`` the 16-bit values are quantised inverse depth:
``z_m = depthParam[0] / (v − depthParam[1])``, NaN where ``v = 0``. A plain ``CompressedImage`` ``png`` (e.g.
``"16UC1; png compressed"``) is a 16-bit grey PNG of millimetres with no header.

Pure: numpy and numba only. PNG decoding is not done here: callers hand in a decoder (``decode_png16``) that turns
PNG bytes into a 2-D uint16 array. The kernels are compiled with ``cache=True``; :func:`warm_up` compiles or loads
them ahead of any timing.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

RVL_FORMAT_16UC1 = "16UC1; compressedDepth rvl"
PNG_FORMAT_16UC1 = "16UC1; compressedDepth png"
CONFIG_HEADER_BYTES = 12  # int32 format + float32 depthParam[2]
INV_DEPTH = 0  # compressed_depth_image_transport's compressionFormat enum (UNDEFINED = -1, INV_DEPTH = 0)
MAX_PIXELS = 1 << 25  # refuse a header claiming more (33.5 Mpx; a corrupt size would otherwise allocate gigabytes)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MM_PER_COUNT_M = 0.001  # 16UC1 depth: millimetres

# numba kernel status codes (0: success)
_OK, _TRUNCATED, _TOO_MANY_PIXELS, _BAD_VALUE, _CODE_TOO_LONG = 0, -1, -2, -3, -4
_STATUS_TEXT = {
    _TRUNCATED: "the RVL stream ends before all pixels are decoded (truncated payload)",
    _TOO_MANY_PIXELS: "an RVL run is longer than the image (corrupt payload)",
    _BAD_VALUE: "an RVL pixel decodes outside 1…65535 (corrupt payload)",
    _CODE_TOO_LONG: "an RVL variable-length code is longer than 10 nibbles (corrupt payload)",
}

Uint16Image = NDArray[np.uint16]
PngDecoder = Callable[[bytes], NDArray[np.generic]]


# ---------------------------------------------------------------- RVL kernels
# The encoder collects nibbles least-significant first in a 64-bit accumulator (one table look-up per pixel, no
# data-dependent branch per output word) and reverses the nibble order of every finished word at the end, which
# gives RVL's most-significant-first words. The decoder first turns the nibble stream into its list of numbers, then
# expands the runs; both passes are branch-light. Hot loops index with unsigned integers: numba then leaves out its
# negative-index wrap-around code (≈ 40 % of the encoder's time).

_LUT_SIZE = 4096  # zigzag values below this (|delta| < 2048 mm) have their code in the table


def _code_table() -> NDArray[np.uint32]:
    """For v < 4096: the code of v with its first nibble lowest (bits 0–15) and its length in bits (bits 16–20)."""
    v = np.arange(_LUT_SIZE, dtype=np.int64)
    n = 1 + (v > 7).astype(np.int64) + (v > 63) + (v > 511)
    spread = (v & 7) | ((v & 0o70) << 1) | ((v & 0o700) << 2) | ((v & 0o7000) << 3)
    more = 0x888 & ((np.int64(1) << (4 * (n - 1))) - 1)  # continuation bits on all but the last nibble
    table: NDArray[np.uint32] = (spread | more | ((4 * n) << 16)).astype(np.uint32)
    return table


_CODES = _code_table()


@njit(cache=True, nogil=True)
def _zero_positions(px):  # type: ignore[no-untyped-def]
    """Indices of the zero pixels of the flat ``px``, then ``px.size`` as a sentinel."""
    count = 0
    for i in range(px.size):
        count += px[np.uint64(i)] == 0
    positions = np.empty(count + 1, dtype=np.int64)
    c = 0
    for i in range(px.size):
        if px[np.uint64(i)] == 0:
            positions[np.uint64(c)] = i
            c += 1
    positions[count] = px.size
    return positions


@njit(cache=True, nogil=True)
def _long_code(value):  # type: ignore[no-untyped-def]
    """Code (first nibble lowest) and length in bits of a value of up to 8 nibbles (< 2^24)."""
    code = np.int64(0)
    nbits = 0
    while True:
        nibble = value & 7
        value >>= 3
        if value:
            nibble |= 8
        code |= nibble << nbits
        nbits += 4
        if not value:
            return code, nbits


@njit(cache=True, nogil=True)
def _put_count(acc, held, out, w, value):  # type: ignore[no-untyped-def]
    """Append the code of a run length (any size) nibble by nibble."""
    while True:
        nibble = value & 7
        value >>= 3
        if value:
            nibble |= 8
        acc |= nibble << held
        held += 4
        if held >= 32:
            out[w] = acc & 0xFFFFFFFF
            w += 1
            acc >>= 32
            held -= 32
        if not value:
            return acc, held, w


@njit(cache=True, nogil=True)
def _reverse_nibbles(out, w0, w1):  # type: ignore[no-untyped-def]
    """Reverse the nibble order of ``out[w0:w1]`` (first nibble lowest → first nibble highest)."""
    for i in range(w0, w1):
        x = np.int64(out[np.uint64(i)])
        x = ((x & 0x0F0F0F0F) << 4) | ((x >> 4) & 0x0F0F0F0F)
        out[np.uint64(i)] = ((x & 0xFF) << 24) | ((x & 0xFF00) << 8) | ((x >> 8) & 0xFF00) | ((x >> 24) & 0xFF)


@njit(cache=True, nogil=True)
def _rvl_encode(px, zeros_at, codes, out, w0):  # type: ignore[no-untyped-def]
    """RVL-code the flat uint16 ``px`` (zero pixels at ``zeros_at``, sentinel-terminated) into ``out`` from word
    ``w0``; returns the end word index."""
    n = px.size
    acc = np.int64(0)
    held = np.int64(0)
    w = w0
    previous = np.int64(0)
    i = 0
    z = 0
    while i < n:
        j = i
        while j < n and zeros_at[z] == j:
            j += 1
            z += 1
        k = zeros_at[z] if j < n else n
        acc, held, w = _put_count(acc, held, out, w, np.int64(j - i))
        acc, held, w = _put_count(acc, held, out, w, np.int64(k - j))
        for m in range(j, k):
            current = np.int64(px[np.uint64(m)])
            delta = current - previous
            previous = current
            zigzag = (delta << 1) ^ (delta >> 63)
            if zigzag < _LUT_SIZE:
                entry = np.int64(codes[np.uint64(zigzag)])
                code = entry & 0xFFFF
                nbits = entry >> 16
            else:
                code, nbits = _long_code(zigzag)
            acc |= code << held
            held += nbits
            out[np.uint64(w)] = acc & 0xFFFFFFFF  # written every time; final once the word is full
            full32 = held & 32  # 32 when a word is full (held < 64)
            w += full32 >> 5
            acc >>= full32
            held &= 31
        i = k
    if held:
        out[w] = acc & 0xFFFFFFFF
        w += 1
    _reverse_nibbles(out, w0, w)
    return w


@njit(cache=True, nogil=True)
def _rvl_numbers(words, numbers):  # type: ignore[no-untyped-def]
    """The numbers coded in RVL ``words`` (trailing padding nibbles read as zeros); returns (count, too_long)."""
    k = np.int64(0)
    value = np.int64(0)
    shift = np.int64(0)
    too_long = np.int64(0)
    for r in range(words.size):
        word = np.int64(words[np.uint64(r)])
        for j in range(8):
            nibble = (word >> (28 - 4 * j)) & 0xF
            value |= (nibble & 7) << shift
            numbers[np.uint64(k)] = value
            more = nibble >> 3
            k += 1 - more
            shift = (shift + 3) * more
            value *= more
            too_long |= np.int64(shift > 27)  # more than 10 nibbles: no valid RVL number is that long
    return k, too_long != 0


@njit(cache=True, nogil=True)
def _rvl_runs(numbers, count, out):  # type: ignore[no-untyped-def]
    """Expand RVL's (zeros, non-zeros, zigzag deltas…) numbers into the flat uint16 ``out``; returns a status."""
    n = out.size
    k = np.int64(0)
    i = np.int64(0)
    previous = np.int64(0)
    while i < n:
        if k + 2 > count:
            return _TRUNCATED
        zeros = np.int64(numbers[k])
        if zeros > n - i:
            return _TOO_MANY_PIXELS
        out[i:i + zeros] = 0
        i += zeros
        nonzeros = np.int64(numbers[k + 1])
        k += 2
        if nonzeros > n - i:
            return _TOO_MANY_PIXELS
        if k + nonzeros > count:
            return _TRUNCATED
        bad = np.int64(0)
        for m in range(nonzeros):
            zigzag = np.int64(numbers[np.uint64(k + m)])
            current = previous + ((zigzag >> 1) ^ -(zigzag & 1))
            bad |= np.int64(current <= 0) | np.int64(current > 65535)
            out[np.uint64(i + m)] = current
            previous = current
        if bad:
            return _BAD_VALUE
        k += nonzeros
        i += nonzeros
    return _OK


# ---------------------------------------------------------------- RVL, Python side
def _flat_u16(depth_mm: NDArray[np.generic]) -> NDArray[np.uint16]:
    if depth_mm.dtype != np.uint16 or depth_mm.ndim != 2:
        raise ValueError(f"RVL codes 2-D uint16 depth; got a {depth_mm.ndim}-D {depth_mm.dtype} array")
    flat: NDArray[np.uint16] = np.ascontiguousarray(depth_mm).reshape(-1)
    return flat


def _word_bound(n_pixels: int) -> int:
    """Upper bound of RVL words for ``n_pixels``: ≤ 6 nibbles a pixel value, ≤ 3 nibbles a pixel of run counts."""
    return (9 * n_pixels + 32) // 8 + 2


def _as_bytes(words: NDArray[np.uint32]) -> NDArray[np.uint8]:
    little: NDArray[np.uint32] = words.astype("<u4", copy=False)
    return little.view(np.uint8)


def rvl_encode(depth_mm: NDArray[np.generic]) -> NDArray[np.uint8]:
    """The bare RVL stream (a multiple of 4 bytes) of a 2-D uint16 image, row-major (0 = no depth); ValueError for
    any other array."""
    flat = _flat_u16(depth_mm)
    words = np.empty(_word_bound(flat.size), dtype=np.uint32)
    end = int(_rvl_encode(flat, _zero_positions(flat), _CODES, words, 0))
    return _as_bytes(words[:end])


def rvl_decode(stream: bytes | bytearray | memoryview | NDArray[np.uint8], width_px: int,
               height_px: int) -> Uint16Image:
    """A (height, width) uint16 image from a bare RVL stream; ValueError for a truncated or corrupt stream."""
    if width_px <= 0 or height_px <= 0 or width_px * height_px > MAX_PIXELS:
        raise ValueError(f"RVL image size {width_px}×{height_px} is empty or implausibly large (corrupt payload)")
    buf = np.frombuffer(stream, dtype=np.uint8)
    n_words = buf.size // 4
    words = buf[: n_words * 4].view("<u4").astype(np.uint32, copy=False)
    numbers = np.empty(words.size * 8, dtype=np.uint32)
    count, too_long = _rvl_numbers(words, numbers)
    if too_long:
        raise ValueError(_STATUS_TEXT[_CODE_TOO_LONG])
    out = np.empty(width_px * height_px, dtype=np.uint16)
    status = int(_rvl_runs(numbers, count, out))
    if status != _OK:
        raise ValueError(_STATUS_TEXT[status])
    image: Uint16Image = out.reshape(height_px, width_px)
    return image


def compressed_depth_rvl(depth_mm: NDArray[np.generic]) -> NDArray[np.uint8]:
    """``CompressedImage.data`` for ``"16UC1; compressedDepth rvl"`` of a 2-D uint16 image (millimetres): config
    header, cols, rows, RVL words; ValueError for any other array."""
    flat = _flat_u16(depth_mm)
    rows, cols = depth_mm.shape
    head_words = (CONFIG_HEADER_BYTES + 8) // 4
    words = np.empty(head_words + _word_bound(flat.size), dtype=np.uint32)
    # format INV_DEPTH (0), depthParam = (0.0, 0.0) as ROS writes them for 16UC1 (all-zero bits), cols, rows
    words[:head_words] = (INV_DEPTH, 0, 0, cols, rows)
    end = int(_rvl_encode(flat, _zero_positions(flat), _CODES, words, head_words))
    return _as_bytes(words[:end])


# ---------------------------------------------------------------- CompressedImage formats
@dataclass(frozen=True)
class CompressedDepthFormat:
    """A parsed ``CompressedImage.format``: the image encoding (``16UC1``, ``32FC1``), the codec (``rvl``, ``png``)
    and whether the payload starts with compressed_depth_image_transport's 12-byte config header."""

    encoding: str
    codec: str
    has_config_header: bool


def parse_format(fmt: str) -> CompressedDepthFormat:
    """Parse a ``CompressedImage.format`` of a depth image; ValueError for colour or lossy formats.

    ``"16UC1; compressedDepth rvl"`` / ``"… png"`` / ``"…; compressedDepth"`` and a bare encoding (older
    compressed_depth_image_transport) carry the config header; ``"png"`` / ``"16UC1; png compressed"`` are plain PNG.
    """
    text = fmt.strip()
    head, sep, tail = text.partition(";")
    encoding = head.strip()
    rest = tail.strip().lower()
    if "compresseddepth" in rest:
        codec = rest.split("compresseddepth", 1)[1].split()
        name = codec[0] if codec else "png"
        if name not in ("png", "rvl"):
            raise ValueError(f"unsupported compressedDepth codec {name!r} in format {fmt!r} (expected png or rvl)")
        return CompressedDepthFormat(_depth_encoding(encoding, fmt), name, True)
    words = (encoding.lower() + " " + rest).split()
    if "png" in words:
        enc = encoding if encoding.lower() not in ("png", "") else "16UC1"
        return CompressedDepthFormat(_depth_encoding(enc, fmt), "png", False)
    if not sep and encoding.upper() in ("16UC1", "MONO16", "32FC1"):
        return CompressedDepthFormat(_depth_encoding(encoding, fmt), "png", True)  # before the codec was named
    raise ValueError(f"CompressedImage format {fmt!r} is not a lossless depth format "
                     "(expected '16UC1; compressedDepth rvl' or '… png', or a 16-bit 'png')")


def _depth_encoding(encoding: str, fmt: str) -> str:
    upper = encoding.upper()
    if upper in ("16UC1", "MONO16"):
        return "16UC1"
    if upper == "32FC1":
        return "32FC1"
    raise ValueError(f"CompressedImage format {fmt!r}: encoding {encoding!r} is not depth (expected 16UC1 or 32FC1)")


def decode_compressed_depth(fmt: str, data: bytes | bytearray | memoryview | NDArray[np.uint8],
                            decode_png16: PngDecoder) -> tuple[NDArray[np.uint16] | NDArray[np.float32], float]:
    """Depth and its unit (m per count) from a ``CompressedImage`` (``format``, ``data``).

    16UC1 gives uint16 millimetres (unit 0.001); 32FC1 compressedDepth gives float32 metres (unit 1.0, NaN where
    there is no depth). ``decode_png16`` turns PNG bytes into a 2-D array of 16-bit values. A truncated or corrupt
    payload raises ValueError with the reason.
    """
    form = parse_format(fmt)
    raw = np.frombuffer(data, dtype=np.uint8)
    params = (0.0, 0.0)
    if form.has_config_header:
        if raw.size <= CONFIG_HEADER_BYTES:
            raise ValueError(f"compressedDepth payload of {raw.size} bytes holds no image after its 12-byte header")
        _, param_a, param_b = struct.unpack("<iff", raw[:CONFIG_HEADER_BYTES].tobytes())
        params = (param_a, param_b)
        raw = raw[CONFIG_HEADER_BYTES:]
    if form.codec == "rvl":
        if raw.size < 8:
            raise ValueError(f"RVL payload of {raw.size} bytes is too short for its size fields")
        cols, rows = struct.unpack("<II", raw[:8].tobytes())
        values = rvl_decode(raw[8:], cols, rows)
    else:
        if raw[: len(PNG_SIGNATURE)].tobytes() != PNG_SIGNATURE:
            raise ValueError("the payload is not a PNG (bad signature)")
        values = _as_uint16(decode_png16(raw.tobytes()))
    if form.encoding == "32FC1":
        if not form.has_config_header:
            raise ValueError(f"format {fmt!r}: 32FC1 depth needs compressedDepth's quantisation header")
        return inverse_depth_m(values, params[0], params[1]), 1.0
    return values, MM_PER_COUNT_M


def _as_uint16(values: NDArray[np.generic]) -> NDArray[np.uint16]:
    if values.ndim != 2:
        raise ValueError(f"the PNG holds a {values.shape} array, not a single-channel depth image")
    if values.dtype == np.uint16:
        same: NDArray[np.uint16] = values.view(np.uint16)
        return same
    if not np.issubdtype(values.dtype, np.integer) or values.dtype.itemsize < 2:
        raise ValueError(f"the PNG holds {values.dtype} pixels, not 16-bit depth")
    if values.size and (int(values.min()) < 0 or int(values.max()) > 65535):
        raise ValueError("the PNG holds values outside 0…65535, not 16-bit depth")
    converted: NDArray[np.uint16] = values.astype(np.uint16)
    return converted


def inverse_depth_m(values: Uint16Image, param_a: float, param_b: float) -> NDArray[np.float32]:
    """compressedDepth's 32FC1 dequantisation in float32: ``a / (v − b)`` metres, NaN where ``v = 0``."""
    a, b = np.float32(param_a), np.float32(param_b)
    v = values.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth: NDArray[np.float32] = np.where(values > 0, a / (v - b), np.float32(np.nan)).astype(np.float32)
    return depth


def warm_up() -> None:
    """Compile (or load from the cache) the RVL kernels, so no JIT time lands in a timed section."""
    tiny = np.array([[0, 7, 65535, 0]], dtype=np.uint16)
    rvl_decode(rvl_encode(tiny), 4, 1)
