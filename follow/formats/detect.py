"""What a source path is, from its magic bytes, suffix or folder layout (reads at most a few bytes per file)."""

from __future__ import annotations

from pathlib import Path

from follow.errors import RecordingError

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".pgm", ".npy")  # depth images, one file a frame
LIST_SUFFIXES = (".txt", ".match", ".csv")  # lists of depth images (TUM depth.txt, associations)
KINDS = ("mcap", "rosbag1", "rosbag2", "images", "pcd")
BAG_KINDS = ("rosbag1", "rosbag2")

_MAGIC = (
    (b"\x89MCAP0\r\n", "mcap"),
    (b"#ROSBAG V2.0", "rosbag1"),
    (b"SQLite format 3\x00", "rosbag2"),
    (b"\x89PNG\r\n\x1a\n", "images"),
    (b"II*\x00", "images"),
    (b"MM\x00*", "images"),
    (b"\x93NUMPY", "images"),
)


def _head(path: Path, n: int = 16) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}", "check the path and permissions") from None


def detect_kind(src: Path) -> str:
    """One of :data:`KINDS`; a RecordingError naming what was found when the source is none of them."""
    if not src.exists():
        raise RecordingError(f"{src} does not exist", "check the path")
    if src.is_dir():
        if (src / "metadata.yaml").is_file():
            return "rosbag2"
        if (src / "depth.txt").is_file() or (src / "depth").is_dir():
            return "images"
        files = [p for p in src.iterdir() if p.is_file()]
        if any(p.suffix.lower() in IMAGE_SUFFIXES for p in files):
            return "images"
        bags = [p.name for p in files if p.suffix in (".bag", ".mcap", ".db3")]
        raise RecordingError(f"{src} is a folder without depth images or a ROS 2 bag (metadata.yaml)",
                             f"give one of its files: {', '.join(sorted(bags))}" if bags else
                             "give a bag, an MCAP, a PCD, depth images or a folder of them")
    head = _head(src)
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if head.startswith((b"P5", b"P2")) and src.suffix.lower() == ".pgm":
        return "images"
    if head.startswith((b"# .PCD", b"VERSION", b"FIELDS")) or src.suffix.lower() == ".pcd":
        return "pcd"
    if src.suffix.lower() in LIST_SUFFIXES:
        return "images"
    if src.suffix.lower() in (".mcap", ".bag", ".db3"):
        raise RecordingError(f"{src} does not start like a {src.suffix} file (bad magic bytes)",
                             "the file is damaged or not what its name says")
    raise RecordingError(f"{src} is not a source follow can import",
                         "give a ROS 1 .bag, a ROS 2 bag, an MCAP, a PCD, depth images (PNG/TIFF/PGM/NPY) or a "
                         "TUM depth.txt")


def bag_kind(path: str | Path) -> str | None:
    """"rosbag1" or "rosbag2" when ``path`` is such a bag (a ROS 2 bag's folder or its ``.db3``), else None."""
    try:
        kind = detect_kind(Path(path))
    except RecordingError:
        return None
    return kind if kind in BAG_KINDS else None
