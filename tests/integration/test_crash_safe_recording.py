"""Recording that loses nothing: kill -9 mid-recording, a full disk, an unwritable path, dropped frames counted."""

from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from follow.errors import RecordingError
from follow.formats.mcap_reader import index_mcap
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.preflight import check_free_space
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig, Profile
from follow.sessions.record import RealtimePacer, record
from tests.conftest import REPO, run_follow

DEPTH_TOPIC = "/kinect2/sd/image_depth_rect"


def complete_depth_messages(path: Path) -> int:
    """Depth messages in the file's complete chunks, counted with mcap's own stream reader (not follow's)."""
    channels: dict[int, str] = {}
    n = 0
    with open(path, "rb") as f:
        try:
            for item in StreamReader(f, validate_crcs=True).records:
                if isinstance(item, Channel):
                    channels[item.id] = item.topic
                elif isinstance(item, Message) and channels.get(item.channel_id) == DEPTH_TOPIC:
                    n += 1
        except Exception:
            pass
    return n


def _wait_for_size(path: Path, min_bytes: int, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            if path.stat().st_size >= min_bytes:
                return
        except FileNotFoundError:  # not yet, or the writability check's probe file, removed again
            pass
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {min_bytes} bytes in {timeout_s} s")


def test_kill_9_mid_recording_leaves_a_replayable_file(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "record", "--scenario", "thesis-xyz", "--duration", "30",
                             "--set", "camera.realtime=true", "-o", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _wait_for_size(out, 100_000, 60.0)  # the first chunk is on disk: capture is running
        time.sleep(2.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        assert proc.stderr is not None
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    flushed = complete_depth_messages(out)
    # flushed at least every second: ≥ 2.5 s of the 30 Hz stream minus one flush interval, minus a little slack
    assert flushed >= 40, flushed
    assert flushed < 30 * 30  # it really was cut short
    replayed = run_follow("replay", str(out), "-o", str(tmp_path / "run.mcap"), "--json")
    assert replayed.returncode == 0, replayed.stderr
    assert "Traceback" not in replayed.stderr
    summary = json.loads(replayed.stdout)
    assert summary["frames"] == flushed


def test_chunks_reach_the_disk_within_the_flush_interval_without_close(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    rec = McapRecorder(path, flush_interval_s=0.2)
    info = CameraInfo.kinect2_sd()
    for k in range(3):
        frame = DepthFrame(stamp_s=k / 30, depth=np.full((info.height, info.width), 1000 + k, np.uint16),
                           depth_unit_m=0.001, info=info, index=k)
        rec.write_depth(frame, DEPTH_TOPIC, "/kinect2/sd/camera_info")
    time.sleep(0.6)  # no further writes: the worker closes the idle chunk on its own
    assert complete_depth_messages(path) == 3
    rec.close()
    assert index_mcap(path).counts[DEPTH_TOPIC] == 3


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG, like a full disk
    resource.setrlimit(resource.RLIMIT_FSIZE, (6_000_000, 6_000_000))


def test_a_full_disk_fails_with_one_line_and_keeps_what_was_written(tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    proc = subprocess.run([sys.executable, "-m", "cli.main", "record", "--scenario", "thesis-xyz", "--duration", "5",
                           "-o", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120,
                          preexec_fn=_limit_file_size)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
    assert "file size limit" in proc.stderr and str(out) in proc.stderr
    flushed = complete_depth_messages(out)
    assert flushed >= 10  # the chunks written before the limit
    replayed = run_follow("replay", str(out), "-o", str(tmp_path / "run.mcap"), "--json")
    assert replayed.returncode == 0, replayed.stderr
    assert json.loads(replayed.stdout)["frames"] == flushed


def test_unwritable_output_fails_before_capture(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    t0 = time.perf_counter()
    proc = run_follow("record", "--scenario", "thesis-xyz", "-o", str(blocker / "rec.mcap"))
    assert proc.returncode == 1
    assert "cannot create directory" in proc.stderr and "Traceback" not in proc.stderr
    assert time.perf_counter() - t0 < 30


def test_too_little_free_space_is_refused_up_front(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="MB free"):
        check_free_space(tmp_path / "x.mcap", 10**18)
    check_free_space(tmp_path / "x.mcap", 1)


def test_pacer_releases_frames_on_their_clock_and_drops_late_ones() -> None:
    pacer = RealtimePacer(late_s=0.05)
    t0 = time.perf_counter()
    assert pacer.admit(10.0)
    assert pacer.admit(10.1)
    assert time.perf_counter() - t0 >= 0.095  # waited for the frame's time
    time.sleep(0.3)
    assert not pacer.admit(10.2)  # 0.2 s late
    assert pacer.admit(10.6)
    assert pacer.dropped == 1


def test_dropped_frames_are_reported_and_stored(tmp_path: Path) -> None:
    """An mcap camera skips two malformed frames; record counts them and writes them to the metadata."""
    src = tmp_path / "src.mcap"
    info = CameraInfo(width=8, height=6, fx=10.0, fy=10.0, cx=4.0, cy=3.0)
    with McapRecorder(src) as rec:
        for k in range(6):
            w = 8 if k not in (2, 4) else 5  # frames 2 and 4 disagree with the camera info
            frame = DepthFrame(stamp_s=k / 30, depth=np.full((6, w), 900, np.uint16), depth_unit_m=0.001,
                               info=info, index=k)
            rec.write_depth(frame, "/cam/depth", "/cam/camera_info")
    profile = Profile(camera=CameraConfig(type="mcap", path=str(src)))
    out = tmp_path / "rec.mcap"
    summary = record(profile, out)
    assert summary.frames == 4 and summary.dropped_frames == 2
    meta = index_mcap(out).metadata["follow.summary"]
    assert meta["frames"] == "4" and meta["dropped_frames"] == "2"
