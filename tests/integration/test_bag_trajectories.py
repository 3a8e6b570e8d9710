"""References and runs as PoseStamped topics of ROS 1 / ROS 2 bags: `follow evaluate REF.bag RUN`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from follow.errors import RecordingError
from follow.evaluate import Trajectory
from follow.formats.trajectories import load_trajectory, write_csv
from tests.conftest import run_cli_json, run_follow, shared_data

T0_S = 1_528_000_000.0
N = 50


def _path(k: int, shift_m: float = 0.0) -> np.ndarray:
    """A 10 cm circle 0.4 m out in front of the base, 50 samples at 10 Hz."""
    a = 2 * np.pi * k / N
    return np.array([0.4 + 0.1 * np.cos(a) + shift_m, -0.3 + 0.1 * np.sin(a), 0.45])


def _pose(store: Any, ros1: bool, k: int, p: np.ndarray) -> Any:
    t = store.types
    ns = round((T0_S + k / 10.0) * 1e9)
    stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    hdr = dict(stamp=stamp, frame_id="base")
    header = t["std_msgs/msg/Header"](seq=k, **hdr) if ros1 else t["std_msgs/msg/Header"](**hdr)
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    return t["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)


def write_pose_bag(path: Path, ros2: bool) -> None:
    """Two PoseStamped topics: /ref (the circle) and /tracked (the circle 2 mm further along x)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    if ros2:
        from rosbags.rosbag2 import Writer as Writer2

        writer: Any = Writer2(path, version=8)
    else:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(path)
    with writer as w:
        conns = {}
        for topic in ("/ref", "/tracked"):
            conns[topic] = w.add_connection(topic, "geometry_msgs/msg/PoseStamped", typestore=store)
        for k in range(N):
            for topic, shift in (("/ref", 0.0), ("/tracked", 0.002)):
                msg = _pose(store, not ros2, k, _path(k, shift))
                raw = store.serialize_cdr(msg, msg.__msgtype__) if ros2 else store.serialize_ros1(msg, msg.__msgtype__)
                w.write(conns[topic], round((T0_S + k / 10.0) * 1e9), raw)


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_pose_topics_of_a_bag_load_as_trajectories(tmp_path: Path, ros2: bool) -> None:
    bag = tmp_path / ("poses" if ros2 else "poses.bag")
    write_pose_bag(bag, ros2)
    ref = load_trajectory(bag, "/ref")
    assert ref.t_s.size == N and ref.t_s[0] == pytest.approx(T0_S) and ref.t_s[-1] == pytest.approx(T0_S + 4.9)
    np.testing.assert_allclose(ref.p_m, np.array([_path(k) for k in range(N)]), atol=1e-12)
    with pytest.raises(RecordingError, match=r"2 PoseStamped topics \(/ref, /tracked\)"):
        load_trajectory(bag)
    with pytest.raises(RecordingError, match=r"no PoseStamped topic /nope"):
        load_trajectory(bag, "/nope")


def test_evaluate_takes_a_bag_reference_and_a_bag_run(tmp_path: Path) -> None:
    bag = tmp_path / "poses.bag"
    write_pose_bag(bag, ros2=False)
    ev = run_cli_json("evaluate", str(bag), str(bag), "--ref-topic", "/ref", "--run-topic", "/tracked")
    assert ev["samples"] == N and ev["rmse_3d_mm"] == pytest.approx(2.0, abs=1e-6)
    assert ev["axes"]["x"]["rmse_mm"] == pytest.approx(2.0, abs=1e-6) and ev["axes"]["y"]["rmse_mm"] < 1e-6
    csv = tmp_path / "ref.csv"
    write_csv(csv, Trajectory(np.array([T0_S + k / 10.0 for k in range(N)]), np.array([_path(k) for k in range(N)])))
    same = run_cli_json("evaluate", str(csv), str(bag), "--run-topic", "/tracked")
    assert same["rmse_3d_mm"] == pytest.approx(ev["rmse_3d_mm"], abs=1e-3)  # the CSV rounds to µm
    proc = run_follow("evaluate", str(bag), str(bag))
    assert proc.returncode == 1 and "2 PoseStamped topics" in proc.stderr and "Traceback" not in proc.stderr


def test_the_real_ros1_bag_reads_as_rosbags_reads_it() -> None:
    """evo's ROS_example.bag: groundtruth, ORB-SLAM and S-PTAM PoseStamped topics, checked against rosbags itself."""
    from rosbags.highlevel import AnyReader

    bag = shared_data("ros", "ROS_example.bag")
    got = load_trajectory(bag, "groundtruth")
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "groundtruth"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    want_t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
    want_p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs])
    order = np.argsort(want_t, kind="stable")
    assert got.t_s.size == len(msgs) == 12765
    np.testing.assert_array_equal(got.t_s, want_t[order])
    np.testing.assert_array_equal(got.p_m, want_p[order])
