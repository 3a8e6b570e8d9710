"""PCD files (PCL's point cloud format, v0.7): read ASCII, binary and binary_compressed; write ASCII and binary.

Organized clouds (``HEIGHT > 1``) keep their ``(H, W)`` layout; NaN points are kept as NaN. Only the fields are
interpreted that the project needs (``x y z``); the others are read into :attr:`PcdCloud.fields` as they are.
An I/O module: it reads and writes files, and raises :class:`RecordingError` with the file's name on bad input.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit
from numpy.typing import NDArray

from follow.errors import RecordingError
from follow.frames import Float32Array

_TYPES = {("F", 4): np.float32, ("F", 8): np.float64, ("U", 1): np.uint8, ("U", 2): np.uint16,
          ("U", 4): np.uint32, ("U", 8): np.uint64, ("I", 1): np.int8, ("I", 2): np.int16, ("I", 4): np.int32,
          ("I", 8): np.int64}
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


@dataclass
class PcdCloud:
    """A PCD file's content.

    Attributes:
        width, height: PCD's WIDTH and HEIGHT (height 1 = unorganized).
        fields: every field by name, each ``(POINTS,)`` or ``(POINTS, COUNT)``, in file order.
        viewpoint: ``tx ty tz qw qx qy qz`` as in the header.
        data_format: ``ascii``, ``binary`` or ``binary_compressed`` (as read).
    """

    width: int
    height: int
    fields: dict[str, NDArray[np.generic]] = field(default_factory=dict)
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    data_format: str = "binary"

    @property
    def organized(self) -> bool:
        """True when the cloud is an image of points (HEIGHT > 1)."""
        return self.height > 1

    def xyz(self) -> Float32Array:
        """The points as float32 metres: ``(H, W, 3)`` when organized, else ``(N, 3)``; NaN kept."""
        try:
            pts = np.stack([self.fields[k].reshape(-1) for k in ("x", "y", "z")], axis=-1).astype(np.float32)
        except KeyError:
            raise RecordingError(f"PCD has no x y z fields (fields: {' '.join(self.fields)})",
                                 "give a cloud with x, y and z") from None
        return pts.reshape(self.height, self.width, 3) if self.organized else pts


@njit(cache=True)
def _lzf_decompress(src, out_size):  # type: ignore[no-untyped-def]
    out = np.empty(out_size, np.uint8)
    ip = 0
    op = 0
    n = src.size
    while ip < n:
        ctrl = int(src[ip])
        ip += 1
        if ctrl < 32:
            length = ctrl + 1
            if op + length > out_size or ip + length > n:
                return out, -1
            out[op : op + length] = src[ip : ip + length]
            op += length
            ip += length
        else:
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n:
                    return out, -1
                length += int(src[ip])
                ip += 1
            if ip >= n:
                return out, -1
            ref -= int(src[ip])
            ip += 1
            length += 2
            if ref < 0 or op + length > out_size:
                return out, -1
            for _ in range(length):  # byte by byte: the reference may overlap the output
                out[op] = out[ref]
                op += 1
                ref += 1
    return out, op


def _lzf_literal(raw: bytes) -> bytes:
    """A valid LZF stream made of literal runs only (no compression; readers of binary_compressed accept it)."""
    out = bytearray()
    for i in range(0, len(raw), 32):
        chunk = raw[i : i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def _parse_header(path: Path, blob: bytes) -> tuple[dict[str, list[str]], int]:
    header: dict[str, list[str]] = {}
    pos = 0
    while pos < len(blob):
        end = blob.find(b"\n", pos)
        if end < 0:
            end = len(blob)
        line = blob[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise RecordingError(f"{path}: not a PCD file (unexpected header line {line[:40]!r})",
                                 "give a PCD v0.7 file written by PCL or `follow filter`")
        header[key] = vals
        if key == "DATA":
            return header, pos
    raise RecordingError(f"{path}: PCD header has no DATA line", "the file is truncated or not a PCD file")


def read_pcd(path: str | Path) -> PcdCloud:
    """Read a PCD file (ASCII, binary or binary_compressed)."""
    p = Path(path)
    try:
        blob = p.read_bytes()
    except OSError as exc:
        raise RecordingError(f"cannot read {p}: {exc.strerror or exc}", "check the path") from None
    header, pos = _parse_header(p, blob)
    try:
        names = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
        width = int(header["WIDTH"][0])
        height = int(header.get("HEIGHT", ["1"])[0])
        npts = int(header.get("POINTS", [str(width * height)])[0])
        fmt = header["DATA"][0].lower()
        dtypes = [np.dtype(_TYPES[(t.upper(), s)]) for t, s in zip(types, sizes, strict=True)]
        if len(counts) != len(names):
            raise ValueError("COUNT")
    except (KeyError, ValueError, IndexError) as exc:
        raise RecordingError(f"{p}: malformed PCD header ({exc})", "FIELDS, SIZE, TYPE, COUNT must match") from None
    if width * height != npts:
        raise RecordingError(f"{p}: WIDTH×HEIGHT = {width * height} but POINTS = {npts}", "fix the header")
    vp = tuple(float(v) for v in header.get("VIEWPOINT", ["0", "0", "0", "1", "0", "0", "0"]))
    cloud = PcdCloud(width, height, {}, vp, fmt)
    body = blob[pos:]
    if fmt == "ascii":
        _read_ascii(p, body, names, dtypes, counts, npts, cloud)
    elif fmt == "binary":
        rec = np.dtype([(n, d, (c,)) if c > 1 else (n, d) for n, d, c in zip(names, dtypes, counts, strict=True)])
        if len(body) < rec.itemsize * npts:
            raise RecordingError(f"{p}: binary data is truncated ({len(body)} of {rec.itemsize * npts} bytes)",
                                 "the file is incomplete")
        arr = np.frombuffer(body, rec, count=npts)
        cloud.fields = {n: np.array(arr[n]) for n in names}
    elif fmt == "binary_compressed":
        _read_compressed(p, body, names, dtypes, counts, npts, cloud)
    else:
        raise RecordingError(f"{p}: unknown PCD DATA format {fmt!r}", "ascii, binary or binary_compressed")
    return cloud


def _read_ascii(p: Path, body: bytes, names: list[str], dtypes: list[np.dtype[np.generic]], counts: list[int],
                npts: int, cloud: PcdCloud) -> None:
    tokens = body.split()
    width = sum(counts)
    if len(tokens) < width * npts:
        raise RecordingError(f"{p}: ASCII data has {len(tokens)} values, header promises {width * npts}",
                             "the file is truncated")
    table = np.array(tokens[: width * npts]).reshape(npts, width)
    col = 0
    for n, d, c in zip(names, dtypes, counts, strict=True):
        cols = table[:, col : col + c]
        try:
            vals = cols.astype(np.float64).astype(d) if d.kind == "f" else cols.astype(np.int64).astype(d)
        except ValueError:
            raise RecordingError(f"{p}: field {n!r} has a value that is not a number", "fix the data") from None
        cloud.fields[n] = vals[:, 0] if c == 1 else vals
        col += c


def _read_compressed(p: Path, body: bytes, names: list[str], dtypes: list[np.dtype[np.generic]], counts: list[int],
                     npts: int, cloud: PcdCloud) -> None:
    if len(body) < 8:
        raise RecordingError(f"{p}: compressed data is truncated", "the file is incomplete")
    comp, raw = (int(x) for x in np.frombuffer(body[:8], "<u4"))
    src = np.frombuffer(body[8 : 8 + comp], np.uint8)
    if len(src) != comp:
        raise RecordingError(f"{p}: compressed data is truncated ({len(src)} of {comp} bytes)",
                             "the file is incomplete")
    out, n = _lzf_decompress(src, raw)
    expected = sum(d.itemsize * c for d, c in zip(dtypes, counts, strict=True)) * npts
    if n != raw or raw != expected:
        raise RecordingError(f"{p}: compressed data is corrupt", "re-export the cloud")
    off = 0
    for name, d, c in zip(names, dtypes, counts, strict=True):  # field-major: all of one field, then the next
        nbytes = d.itemsize * c * npts
        vals = np.frombuffer(out[off : off + nbytes].tobytes(), d).reshape(npts, c)
        cloud.fields[name] = vals[:, 0].copy() if c == 1 else vals.copy()
        off += nbytes


def write_pcd(path: str | Path, points: Float32Array, *, data_format: str = "binary",
              viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)) -> None:
    """Write an ``x y z`` float32 cloud: ``(N, 3)`` unorganized or ``(H, W, 3)`` organized (NaN allowed).

    ``data_format``: ``ascii``, ``binary`` or ``binary_compressed`` (literal LZF runs; valid for PCL's reader).
    """
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim == 3 and pts.shape[-1] == 3:
        height, width = pts.shape[:2]
    elif pts.ndim == 2 and pts.shape[-1] == 3:
        height, width = 1, pts.shape[0]
    else:
        raise ValueError(f"points must be (N, 3) or (H, W, 3), got {pts.shape}")
    flat = np.ascontiguousarray(pts.reshape(-1, 3))
    n = len(flat)
    head = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT {' '.join(f'{v:g}' for v in viewpoint)}\nPOINTS {n}\n"
        f"DATA {data_format}\n"
    )
    if data_format == "ascii":
        body = "".join(" ".join("nan" if v != v else f"{v:.9g}" for v in row) + "\n" for row in flat.tolist()).encode()
    elif data_format == "binary":
        body = flat.astype("<f4").tobytes()
    elif data_format == "binary_compressed":
        raw = np.ascontiguousarray(flat.T).astype("<f4").tobytes()
        comp = _lzf_literal(raw)
        body = np.array([len(comp), len(raw)], "<u4").tobytes() + comp
    else:
        raise ValueError(f"data_format must be ascii, binary or binary_compressed, got {data_format!r}")
    try:
        Path(path).write_bytes(head.encode("ascii") + body)
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {exc.strerror or exc}", "check the folder exists and is writable") \
            from None
