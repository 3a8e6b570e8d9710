"""Depth image sequences: PNG / TIFF / PGM / NPY files, a folder of them, or a TUM-style list or association file.

Time stamps come from ``--rate`` when given, else from the list file (TUM ``depth.txt``, ``associate.py`` output),
else from the file names (``1305031102.160407.png``, PCL grabber ``frame_20121214T142255.814212_depth.tiff``), else
30 Hz is assumed (and said). Intrinsics come from the options, else a PCL grabber ``.xml`` beside the images.
"""

from __future__ import annotations

import datetime as dt
import logging
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from follow.errors import ConfigError, RecordingError
from follow.formats.detect import IMAGE_SUFFIXES, LIST_SUFFIXES
from follow.frames import CameraInfo, DepthFrame
from follow.importers.base import ImportOptions
from follow.importers.intrinsics import Intrinsics, load_intrinsics

log = logging.getLogger(__name__)

TUM_DEPTH_UNIT_M = 1.0 / 5000.0  # the TUM RGB-D benchmark's depth PNGs: 5000 counts per metre
ASSUMED_RATE_HZ = 30.0
IMAGE_DEPTH_ENCODINGS = ("plain", "sun")  # counts as stored, or SUN RGB-D's bit-rotated 16 bits
_GRABBER_STAMP = re.compile(r"(\d{8}T\d{6}(?:\.\d+)?)")
_FLOAT_STAMP = re.compile(r"^\d+\.\d+$")


def read_depth_image(path: Path) -> NDArray[np.uint16] | NDArray[np.float32]:
    """One depth image as uint16 counts or float32 metres; a RecordingError for colour, 8-bit or unreadable files."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False)
        elif suffix in (".tif", ".tiff"):
            import tifffile

            data = tifffile.imread(path)
        else:
            from PIL import Image

            with Image.open(path) as image:
                if image.mode in ("RGB", "RGBA", "P", "CMYK", "YCbCr", "LA", "1"):
                    raise RecordingError(f"{path} is a {image.mode} image, not a depth image",
                                         "give the 16-bit depth images (not the colour ones)")
                data = np.asarray(image)
    except RecordingError:
        raise
    except Exception as exc:
        raise RecordingError(f"cannot read {path} as an image ({type(exc).__name__}: {exc})",
                             "give 16-bit PNG, TIFF, PGM or .npy depth images") from None
    if data.ndim != 2:
        raise RecordingError(f"{path} has shape {data.shape}, not a single-channel depth image",
                             "give the 16-bit depth images (not the colour ones)")
    if data.dtype == np.uint8 or data.dtype == np.bool_:
        raise RecordingError(f"{path} is an 8-bit image, not depth", "give 16-bit (or float) depth images")
    if np.issubdtype(data.dtype, np.floating):
        floats: NDArray[np.float32] = data.astype(np.float32)
        return floats
    if data.size and (data.min() < 0 or data.max() > 65535):
        raise RecordingError(f"{path} holds values outside 0…65535", "give 16-bit depth images")
    counts: NDArray[np.uint16] = data.astype(np.uint16)
    return counts


def unrotate_sun_depth(depth: NDArray[np.uint16] | NDArray[np.float32]) -> NDArray[np.uint16]:
    """SUN RGB-D's bit-rotated 16-bit depth → millimetres: ``(d >> 3) | (d << 13)`` in 16 bits."""
    d = depth.astype(np.uint16)
    return np.asarray((d >> np.uint16(3)) | (d << np.uint16(13)), dtype=np.uint16)


def _stamp_from_name(path: Path) -> float | None:
    """Seconds from a file name: a PCL grabber date-time (UTC) or a decimal Unix time; None otherwise."""
    m = _GRABBER_STAMP.search(path.name)
    if m:
        text = m.group(1)
        fmt = "%Y%m%dT%H%M%S.%f" if "." in text else "%Y%m%dT%H%M%S"
        return dt.datetime.strptime(text, fmt).replace(tzinfo=dt.UTC).timestamp()
    stem = path.name
    for suffix in IMAGE_SUFFIXES:
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
    return float(stem) if _FLOAT_STAMP.match(stem) else None


def _natural_key(path: Path) -> list[object]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _parse_list(path: Path) -> list[tuple[float | None, Path]]:
    """Entries of a TUM list (``t file``), an association (``t rgb t depth``) or a match file (``depth rgb``)."""
    entries: list[tuple[float | None, Path]] = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"cannot read {path} as a text list of images ({exc})", "give a folder or images") from None
    for line in lines:
        tokens = line.replace(",", " ").split()
        if not tokens or tokens[0].startswith("#"):
            continue
        images = [i for i, t in enumerate(tokens) if t.lower().endswith(IMAGE_SUFFIXES)]
        if not images:
            continue
        pick = next((i for i in images if "depth" in tokens[i].lower()), images[-1] if len(images) > 1 else images[0])
        stamp: float | None = None
        if pick > 0:
            try:
                stamp = float(tokens[pick - 1])
            except ValueError:
                stamp = None
        entries.append((stamp, path.parent / tokens[pick]))
    if not entries:
        raise RecordingError(f"{path} lists no image files", "give a TUM depth.txt, an association file, or a folder")
    return entries


def _images_in(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)


def sequence_entries(src: Path) -> tuple[list[tuple[float | None, Path]], str]:
    """The images of ``src`` with their listed stamps (None when not listed), and how they were found."""
    if src.is_file() and src.suffix.lower() in LIST_SUFFIXES:
        return _parse_list(src), "list"
    if src.is_file():
        return [(None, src)], "file"
    if (src / "depth.txt").is_file():
        return _parse_list(src / "depth.txt"), "list"
    folder = src / "depth" if (src / "depth").is_dir() else src
    images = _images_in(folder)
    if not images:
        raise RecordingError(f"{src} holds no depth images ({', '.join(IMAGE_SUFFIXES)})",
                             "give a folder of 16-bit depth images, a TUM depth.txt, or a bag / MCAP file")
    return [(None, p) for p in images], "folder"


def _sidecar_intrinsics(src: Path, first: Path) -> tuple[Intrinsics, Path | None]:
    """A PCL grabber .xml beside the images: ``frame_X.xml`` for ``frame_X_depth.tiff``, or the folder's only .xml."""
    candidates = [first.with_name(first.name.split("_depth")[0] + ".xml")] if "_depth" in first.name else []
    folder = src if src.is_dir() else src.parent
    xmls = sorted(folder.glob("*.xml"))
    if len(xmls) == 1:
        candidates.append(xmls[0])
    for c in candidates:
        if c.is_file():
            return load_intrinsics(c), c
    return Intrinsics(), None


class ImageSequence:
    """Depth frames from image files, with intrinsics and depth unit from the options or a sidecar file."""

    kind = "images"

    def __init__(self, src: Path, options: ImportOptions) -> None:
        self.src = src
        if options.depth_encoding not in IMAGE_DEPTH_ENCODINGS:
            raise ConfigError(f"--depth-encoding {options.depth_encoding!r} is unknown",
                              "use plain (counts) or sun (SUN RGB-D's bit-rotated PNGs)")
        self._sun_rotated = options.depth_encoding == "sun"
        entries, found = sequence_entries(src)
        missing = [p for _, p in entries if not p.is_file()]
        if missing:
            raise RecordingError(f"{len(missing)} listed images do not exist, e.g. {missing[0]}",
                                 "check the list file and the folder it points to")
        base = Intrinsics()
        where = "options"
        if options.intrinsics_file is not None:
            base, where = load_intrinsics(options.intrinsics_file), str(options.intrinsics_file)
        else:
            side, side_path = _sidecar_intrinsics(src, entries[0][1])
            if side_path is not None:
                base, where = side, str(side_path)
        self.intrinsics = base.overridden_by(options.intrinsics)
        first = read_depth_image(entries[0][1])
        self._info: CameraInfo = self.intrinsics.camera_info(first.shape[1], first.shape[0], options.frame_id, str(src))
        tum = found == "list" and all(stamp is not None for stamp, _ in entries)  # TUM lists carry stamps
        self.unit_m = self.intrinsics.unit_for(first, TUM_DEPTH_UNIT_M if tum else 0.001)
        self.details = {"images": str(len(entries)), "found_as": found, "intrinsics_from": where,
                        "depth_unit_m": f"{self.unit_m:g}"}
        self._entries = self._stamped(entries, options.rate_hz)
        self.total = len(self._entries)
        self.skipped = 0

    def _stamped(self, entries: list[tuple[float | None, Path]], rate_hz: float | None) -> list[tuple[float, Path]]:
        if rate_hz is not None:
            if rate_hz <= 0:
                raise ConfigError(f"--rate {rate_hz} is not positive", "give the frame rate in Hz")
            self.details["stamps"] = f"--rate {rate_hz:g} Hz"
            return [(k / rate_hz, p) for k, (_, p) in enumerate(entries)]
        listed = [s for s, _ in entries]
        if all(s is not None for s in listed):
            self.details["stamps"] = "list file"
            return sorted(((float(s), p) for s, p in entries if s is not None), key=lambda e: e[0])
        named = [_stamp_from_name(p) for _, p in entries]
        if all(s is not None for s in named):
            self.details["stamps"] = "file names"
            return sorted(((float(s), p) for s, (_, p) in zip(named, entries, strict=True) if s is not None),
                          key=lambda e: e[0])
        self.details["stamps"] = f"{ASSUMED_RATE_HZ:g} Hz assumed (pass --rate)"
        return [(k / ASSUMED_RATE_HZ, p) for k, (_, p) in enumerate(entries)]

    @property
    def info(self) -> CameraInfo:
        """The intrinsics every frame carries."""
        return self._info

    def frames(self) -> Iterator[DepthFrame]:
        """Frames in time order; an image of another size than the first is skipped and counted."""
        for index, (stamp, path) in enumerate(self._entries):
            depth = read_depth_image(path)
            if self._sun_rotated and depth.dtype == np.uint16:
                depth = unrotate_sun_depth(depth)
            if depth.shape != (self._info.height, self._info.width):
                self.skipped += 1
                log.warning("%s: skipping %s (%d×%d, the sequence is %d×%d)", self.src, path.name, depth.shape[1],
                            depth.shape[0], self._info.width, self._info.height)
                continue
            unit = 1.0 if depth.dtype == np.float32 and self.intrinsics.depth_unit_m is None else self.unit_m
            yield DepthFrame(stamp_s=stamp, depth=depth, depth_unit_m=unit, info=self._info, index=index)
