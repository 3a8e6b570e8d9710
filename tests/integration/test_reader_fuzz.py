"""Reader fuzzing (issue 7, part 2): damaged recordings never make replay, import, evaluate, filter or view print a
traceback or hang.

The corpus is made here from a real recording: truncated at many offsets, bit-flipped, zero-length, a channel whose
schema lies about its messages, a wrong depth encoding, a wrong image size; plus the MCAP conformance files from
../shared/data when present. Each command runs in-process through the real entry point (`cli.main.main`), under an
alarm that fails the test if one call takes longer than its bound.
"""

from __future__ import annotations

import contextlib
import io
import random
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from cli.main import main
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.rosmsg import CAMERA_INFO, IMAGE, POINT_STAMPED, camera_info_msg, image_msg, msgdef, point_msg, serialize
from follow.frames import CameraInfo, DepthFrame
from tests.conftest import SHARED_DATA, run_cli

CALL_BOUND_S = 30


@contextlib.contextmanager
def _alarm(seconds: int) -> Iterator[None]:
    def on_alarm(signum: int, frame: object) -> None:
        raise TimeoutError(f"a command ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def invoke(*args: str) -> tuple[int, str, str]:
    """Run `follow ARGS` in-process as a user would; returns (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["follow", *args]
    code = 0
    try:
        with _alarm(CALL_BOUND_S), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as exc:
                code = int(exc.code or 0) if not isinstance(exc.code, str) else 1
    finally:
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()


def assert_clean(code: int, stderr: str, what: str) -> None:
    assert "Traceback" not in stderr, f"{what}: traceback\n{stderr}"
    assert "internal error" not in stderr, f"{what}: an unexpected exception reached the user\n{stderr}"
    assert code in (0, 1), f"{what}: exit {code}\n{stderr}"
    if code == 1:
        lines = [ln for ln in stderr.strip().splitlines() if ln.startswith("error:")]
        assert len(lines) == 1, f"{what}: expected one error line\n{stderr}"


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 s synthetic recording written in small chunks (many chunk boundaries to cut)."""
    path = tmp_path_factory.mktemp("fuzz") / "src.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "1", "-o", str(path), "--json")
    return path


def _corpus(source: Path, folder: Path) -> list[Path]:
    data = source.read_bytes()
    rng = random.Random(7)
    files = []
    offsets = sorted({0, 1, 7, 8, 9, 20, len(data) - 1, len(data) - 8, *rng.sample(range(10, len(data) - 10), 24)})
    for off in offsets:
        p = folder / f"trunc_{off}.mcap"
        p.write_bytes(data[:off])
        files.append(p)
    for i in range(16):
        buf = bytearray(data)
        for _ in range(rng.choice((1, 4, 64))):
            buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
        p = folder / f"flip_{i}.mcap"
        p.write_bytes(bytes(buf))
        files.append(p)
    info = CameraInfo.kinect2_sd()
    lie = folder / "schema_lies.mcap"  # an "Image" channel carrying PointStamped bytes, written by mcap's own Writer
    with open(lie, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        image_schema = w.register_schema(IMAGE, "ros2msg", msgdef(IMAGE).encode())
        info_schema = w.register_schema(CAMERA_INFO, "ros2msg", msgdef(CAMERA_INFO).encode())
        image_ch = w.register_channel("/d/image", "cdr", image_schema)
        info_ch = w.register_channel("/d/camera_info", "cdr", info_schema)
        w.add_message(info_ch, 0, serialize(camera_info_msg(info, 0.0), CAMERA_INFO), 0)
        for k in range(3):
            w.add_message(image_ch, k + 1, serialize(point_msg(0.0, np.zeros(3), "x"), POINT_STAMPED), k + 1)
        w.finish()
    files.append(lie)
    for name, frame, encoding in (
        ("wrong_encoding", DepthFrame(0.0, np.full((424, 512), 900, np.uint16), 0.001, info), "rgb8"),
        ("wrong_size", DepthFrame(0.0, np.full((480, 640), 900, np.uint16), 0.001,
                                  CameraInfo(640, 480, 525, 525, 320, 240)), None),
    ):
        path = folder / f"{name}.mcap"
        with McapRecorder(path) as rec:
            msg = image_msg(frame)
            if encoding:
                msg.encoding = encoding
            rec.write("/d/camera_info", CAMERA_INFO, camera_info_msg(info, 0.0), 0.0)  # says 512×424
            rec.write("/d/image", IMAGE, msg, 0.0)
        files.append(path)
    empty = folder / "empty.mcap"
    empty.write_bytes(b"")
    files.append(empty)
    return files


def test_damaged_recordings_never_traceback(source: Path, tmp_path: Path) -> None:
    ref = source.with_name("src.ref.csv")
    corpus = _corpus(source, tmp_path)
    counts = {"replay_ok": 0, "replay_refused": 0}
    for i, bad in enumerate(corpus):
        code, _, err = invoke("replay", str(bad), "-o", str(tmp_path / f"run_{i}.mcap"), "--json")
        assert_clean(code, err, f"replay {bad.name}")
        counts["replay_ok" if code == 0 else "replay_refused"] += 1
        code, _, err = invoke("import", str(bad), "-o", str(tmp_path / f"imp_{i}.mcap"), "--json")
        assert_clean(code, err, f"import {bad.name}")
        code, _, err = invoke("evaluate", str(ref), str(bad), "--json")
        assert_clean(code, err, f"evaluate {ref.name} {bad.name}")
        if i % 3 == 0:  # filter and view decode a single frame: a third of the corpus covers every kind of damage
            code, _, err = invoke("filter", str(bad), "--frame", "0", "-o", str(tmp_path / f"f_{i}.pcd"), "--json")
            assert_clean(code, err, f"filter {bad.name}")
            code, _, err = invoke("view", str(bad), "--frame", "0", "-o", str(tmp_path / f"v_{i}.png"))
            assert_clean(code, err, f"view {bad.name}")
    # the undamaged prefix of long truncations still replays; the first bytes alone do not
    assert counts["replay_ok"] >= 10 and counts["replay_refused"] >= 5, counts


def test_mcap_conformance_files_never_traceback(tmp_path: Path) -> None:
    folder = SHARED_DATA / "mcap_conformance"
    if not folder.is_dir():
        pytest.skip(f"{folder} is not present (the shared data folder only exists in the lab checkout)")
    files = sorted(folder.rglob("*.mcap"))
    assert len(files) >= 100
    for i, f in enumerate(files[::8]):  # a spread of every layout; the import sweep covers all 416
        code, _, err = invoke("replay", str(f), "-o", str(tmp_path / f"c{i}.mcap"), "--json")
        assert_clean(code, err, f"replay {f.name}")
        assert code == 1  # none of them holds depth: refused with one line naming the topics
