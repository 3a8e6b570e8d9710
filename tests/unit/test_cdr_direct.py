"""The run's per-cycle messages written as CDR directly (PoseStamped, PointStamped, JointState) are byte-identical to
rosbags' serialisation of the same messages, for any stamp, frame id, rotation and joint count."""

from __future__ import annotations

import numpy as np
import pytest

from follow.formats import rosmsg
from follow.geometry import rotvec_to_matrix


@pytest.mark.parametrize("seed", range(4))
def test_direct_cdr_equals_rosbags(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for i in range(300):
        t = float(rng.uniform(0, 2e9)) if i % 3 else float(rng.uniform(0, 100))
        T = np.eye(4)
        T[:3, :3] = rotvec_to_matrix(*(rng.normal(size=3) * rng.uniform(0, 3.14)))
        T[:3, 3] = rng.normal(size=3)
        frame = ["base", "", "kinect2_ir_optical_frame", "ab", "a" * 13][i % 5]
        assert rosmsg.pose_cdr(t, T, frame) == rosmsg.serialize(rosmsg.pose_msg(t, T, frame), rosmsg.POSE_STAMPED)
        p = rng.normal(size=3)
        assert rosmsg.point_cdr(t, p, frame) == rosmsg.serialize(rosmsg.point_msg(t, p, frame), rosmsg.POINT_STAMPED)
        q, qd = rng.normal(size=6), (rng.normal(size=6) if i % 2 else None)
        assert (rosmsg.joint_state_cdr(t, q, qd)
                == rosmsg.serialize(rosmsg.joint_state_msg(t, q, qd), rosmsg.JOINT_STATE))
        n = i % 7
        names = tuple(f"j{'x' * k}" for k in range(n))
        qq = rng.normal(size=n)
        assert (rosmsg.joint_state_cdr(t, qq, qq if i % 2 else None, names)
                == rosmsg.serialize(rosmsg.joint_state_msg(t, qq, qq if i % 2 else None, names), rosmsg.JOINT_STATE))


def test_direct_cdr_decodes_to_the_values() -> None:
    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 0.3)
    msg = rosmsg.deserialize(rosmsg.pose_cdr(12.5, T, "base"), rosmsg.POSE_STAMPED)
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (0.1, -0.2, 0.3)
    assert msg.pose.orientation.w == 1.0 and rosmsg.stamp_of(msg) == 12.5 and msg.header.frame_id == "base"
    js = rosmsg.deserialize(rosmsg.joint_state_cdr(1.0, np.arange(6.0), -np.arange(6.0)), rosmsg.JOINT_STATE)
    assert list(js.name) == list(rosmsg.UR_JOINT_NAMES)
    assert js.position.tolist() == list(range(6)) and js.velocity.tolist() == [-float(v) for v in range(6)]
