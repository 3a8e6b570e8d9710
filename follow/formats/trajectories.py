"""Reading and writing trajectories: CSV ``t,x,y,z``, TUM text, or a PoseStamped topic of an MCAP or a ROS bag."""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from follow.errors import RecordingError
from follow.evaluate import Trajectory, peak_speed_m_s
from follow.formats import rosmsg
from follow.formats.mcap_reader import index_mcap, iter_messages
from follow.formats.topics import MCAP_MAGIC, REFERENCE_POSE_TOPIC

RUN_TCP_TOPIC = "/follow/tcp_pose"
RUN_TARGET_TOPIC = "/follow/target"


def write_csv(path: str | Path, trajectory: Trajectory) -> None:
    """Write ``t,x,y,z`` (seconds, metres) with a header row; each of the trajectory's ``no_hand_t_s`` is a row
    ``t,nan,nan,nan`` in time order (no hand in view then)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    rows = [(float(t), f"{x:.6f}", f"{y:.6f}", f"{z:.6f}") for t, (x, y, z) in zip(trajectory.t_s, trajectory.p_m,
                                                                                   strict=True)]
    rows += [(float(t), "nan", "nan", "nan") for t in trajectory.no_hand_t_s]
    rows.sort(key=lambda r: r[0])
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "y", "z"])
        for t, *xyz in rows:
            w.writerow([f"{t:.6f}", *xyz])


def _read_csv(path: Path) -> Trajectory:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise RecordingError(f"{path} is empty", "a reference CSV needs the header t,x,y,z and one row per sample")
    header = [h.strip().lower() for h in rows[0]]
    if header[:4] != ["t", "x", "y", "z"]:
        raise RecordingError(f"{path}: expected the header t,x,y,z, found {','.join(rows[0])}",
                             "write seconds and metres under the header t,x,y,z")
    try:
        data = np.array([[float(v) for v in r[:4]] for r in rows[1:] if r], dtype=np.float64).reshape(-1, 4)
    except ValueError as exc:
        raise RecordingError(f"{path}: a row is not numeric ({exc})", "every row needs four numbers t,x,y,z") from None
    # a row of nan positions is a frame with no hand in view: kept apart, as its time, for the evaluation
    no_hand = np.isfinite(data[:, 0]) & ~np.all(np.isfinite(data[:, 1:4]), axis=1)
    return Trajectory(data[:, 0], data[:, 1:4], no_hand_t_s=data[no_hand, 0])


def _read_tum(path: Path) -> Trajectory:
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except ValueError as exc:
        raise RecordingError(f"{path}: not TUM text ({exc})", "TUM rows are: t tx ty tz qx qy qz qw") from None
    if data.shape[1] != 8:
        raise RecordingError(f"{path}: TUM rows need 8 columns, found {data.shape[1]}", "t tx ty tz qx qy qz qw")
    return Trajectory(data[:, 0], data[:, 1:4])


def _pose_topic(path: Path, topics: dict[str, str], topic: str | None) -> str:
    """The PoseStamped topic to read: ``topic``, else follow's reference or TCP topic, else the only one there is."""
    poses = [t for t, s in topics.items() if s == rosmsg.POSE_STAMPED]
    if topic is None:
        for preferred in (REFERENCE_POSE_TOPIC, RUN_TCP_TOPIC):
            if preferred in topics:
                return preferred
        if len(poses) != 1:
            raise RecordingError(f"{path} has {len(poses)} PoseStamped topics ({', '.join(poses) or 'none'})",
                                 "name the one to use (--ref-topic / --run-topic) or give a CSV/TUM file")
        return poses[0]
    if topics.get(topic) != rosmsg.POSE_STAMPED:
        raise RecordingError(f"{path} has no PoseStamped topic {topic}",
                             f"PoseStamped topics found: {', '.join(poses) or 'none'}")
    return topic


def _poses(path: Path, topic: str, messages: Iterable[Any]) -> Trajectory:
    """Header stamps (s) and positions (m) of PoseStamped messages (undecodable ones, None, are skipped)."""
    ts, ps = [], []
    for msg in messages:
        if msg is not None:
            ts.append(rosmsg.stamp_of(msg))
            ps.append(rosmsg.pose_position(msg))
    if not ts:
        raise RecordingError(f"{path}: topic {topic} holds no readable messages", "check the recording")
    return Trajectory(np.array(ts), np.array(ps))


def _read_mcap(path: Path, topic: str | None) -> Trajectory:
    chosen = _pose_topic(path, index_mcap(path).topics, topic)
    return _poses(path, chosen, (msg for *_, msg in iter_messages(path, {chosen})))


def _read_bag(path: Path, topic: str | None) -> Trajectory:
    from follow.formats.bags import RosbagsMessages

    bag = RosbagsMessages(path)
    chosen = _pose_topic(path, bag.topics, topic)
    return _poses(path, chosen, (msg for *_, msg in bag.messages({chosen})))


def _is_mcap(path: Path) -> bool:
    """Whether ``path`` is a file that starts with MCAP's magic bytes."""
    if not path.is_file():
        return False
    with open(path, "rb") as f:
        return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def load_joint_commands(run: str | Path, topic: str = "/follow/joint_command") -> tuple[np.ndarray, np.ndarray] | None:
    """Time stamps (N,) s and joint positions (N, 6) rad of a run's commands; None when the run has none."""
    p = Path(run)
    if not _is_mcap(p):
        return None
    if index_mcap(p).topics.get(topic) != rosmsg.JOINT_STATE:
        return None
    ts, qs = [], []
    for _, _, _, msg in iter_messages(p, {topic}):
        ts.append(rosmsg.stamp_of(msg))
        qs.append(np.asarray(msg.position, dtype=np.float64))
    return (np.array(ts), np.array(qs)) if ts else None


def load_targets(run: str | Path, topic: str = RUN_TARGET_TOPIC) -> Trajectory | None:
    """A run's targets: header stamps (s) and points (m, camera frame) of its PointStamped ``topic``, one per frame
    that had a target. An MCAP with the topic but no message gives an empty trajectory; None when ``run`` is not an
    MCAP or has no such topic (a CSV, a bag, an older run)."""
    p = Path(run)
    if not _is_mcap(p) or index_mcap(p).topics.get(topic) != rosmsg.POINT_STAMPED:
        return None
    ts, ps = [], []
    for _, _, _, msg in iter_messages(p, {topic}):
        ts.append(rosmsg.stamp_of(msg))
        ps.append((msg.point.x, msg.point.y, msg.point.z))
    return Trajectory(np.array(ts, dtype=np.float64), np.array(ps, dtype=np.float64).reshape(-1, 3))


def load_arm_delay_ms(run: str | Path) -> float | None:
    """The arm's command → motion delay (ms) a run last predicted over (``arm_delay_ms`` of its ``/follow/timing``,
    identified online or fixed by the profile); None for a file without it (a CSV, a bag, an older run)."""
    from follow.formats.runlog import TIMING_TOPIC

    p = Path(run)
    if not _is_mcap(p):
        return None
    if TIMING_TOPIC not in index_mcap(p).topics:
        return None
    found: float | None = None
    for _, _, _, msg in iter_messages(p, {TIMING_TOPIC}):
        for status in getattr(msg, "status", [msg]):
            for kv in getattr(status, "values", ()):
                if kv.key == "arm_delay_ms":
                    found = float(kv.value)
    return found


def arm_peak_tcp_speed_m_s(run: str | Path, topic: str = "/follow/joint_states") -> float | None:
    """The arm's measured peak TCP speed (m/s) in a run: max ``|J(q) q̇|`` over its joint states — positions and the
    speeds the run derived in the controller's own clock — with the kinematics of the run's profile (UR5 when it
    has none). Unlike a chord over ``/follow/tcp_pose``, whose stamps are the host's in a live run (a controller
    sample that arrives 0.7 ms after the previous one looks 3× as fast), this is the arm's speed. None without
    joint states (a CSV, a bag, a foreign run)."""
    from follow.formats.mcap_reader import profile_yaml_of
    from follow.kinematics import model_by_name

    p = Path(run)
    if not _is_mcap(p):
        return None
    if index_mcap(p).topics.get(topic) != rosmsg.JOINT_STATE:
        return None
    name = "UR5"
    text = profile_yaml_of(p)
    if text:
        import yaml

        robot = (yaml.safe_load(text) or {}).get("robot") or {}
        name = str(robot.get("model", name))
    model = model_by_name(name)
    peak: float | None = None
    for _, _, _, msg in iter_messages(p, {topic}):
        q = np.asarray(msg.position, dtype=np.float64)
        qd = np.asarray(msg.velocity, dtype=np.float64)
        if q.shape != (6,) or qd.shape != (6,) or not (np.isfinite(q).all() and np.isfinite(qd).all()):
            continue
        v = float(np.linalg.norm(model.jacobian(q)[:3] @ qd))
        peak = v if peak is None else max(peak, v)
    return peak


def run_peak_tcp_speed_m_s(run: str | Path, tcp: Trajectory) -> float | None:
    """The peak TCP speed (m/s) the safety envelope bounds, the one figure every command reports: the arm's own
    ``max |J(q) q̇|`` (:func:`arm_peak_tcp_speed_m_s`) when ``run`` has joint states, else the chord speed of its
    TCP trajectory ``tcp`` (a CSV, TUM file or foreign bag). None with neither."""
    arm = arm_peak_tcp_speed_m_s(run)
    return arm if arm is not None else peak_speed_m_s(tcp)


def load_trajectory(path: str | Path, topic: str | None = None) -> Trajectory:
    """Load a trajectory from CSV, TUM text, an MCAP or a ROS 1 / ROS 2 bag (a PoseStamped topic: ``topic``, else
    the reference or the run's TCP, else the only PoseStamped topic). Stamps in seconds, positions in metres."""
    from follow.formats.detect import bag_kind

    p = Path(path)
    if p.exists() and bag_kind(p) is not None:
        return _read_bag(p, topic)
    if not p.is_file():
        raise RecordingError(f"{p} does not exist", "check the path")
    with open(p, "rb") as f:
        head = f.read(8)
    if head == b"\x89MCAP0\r\n":
        return _read_mcap(p, topic)
    if not head:
        raise RecordingError(f"{p} is empty", "give a CSV (t,x,y,z), TUM text or MCAP trajectory")
    if p.suffix.lower() == ".mcap":
        raise RecordingError(f"{p} is not an MCAP file (bad magic bytes)", "check the path; the file may be damaged")
    if p.suffix.lower() == ".csv":
        return _read_csv(p)
    first = ""
    with open(p, errors="replace") as f:
        for line in f:
            if line.strip() and not line.lstrip().startswith("#"):
                first = line
                break
    if first.replace(" ", "").lower().startswith("t,x,y,z"):
        return _read_csv(p)
    return _read_tum(p)
