"""The fake UR controller on its own: RTDE framing and types, recipes (NOT_FOUND / IN_USE), streaming rate,
script parsing and the plant. A raw Python socket client stands in for ur_rtde here (no GIL deadlock)."""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest

from tests.fake_ur import protocol as p
from tests.fake_ur.plant import Plant, fk_ur5, rotvec_from_matrix, tcp_pose
from tests.fake_ur.server import FakeController, Options, parse_fault


def test_recipe_pack_unpack_round_trip() -> None:
    names = ["timestamp", "actual_q", "runtime_state", "robot_mode", "input_int_register_0", "joint_mode"]
    types = [p.field_type(n) or "" for n in names]
    assert types == ["DOUBLE", "VECTOR6D", "UINT32", "INT32", "INT32", "VECTOR6INT32"]
    r = p.Recipe(3, names, types)
    values = {"timestamp": 1.5, "actual_q": (1, 2, 3, 4, 5, 6), "runtime_state": 2, "robot_mode": -1,
              "input_int_register_0": 11, "joint_mode": (253,) * 6}
    packed = r.pack(values)
    assert packed[0] == 3 and len(packed) == 1 + 8 + 48 + 4 + 4 + 4 + 24
    back = r.unpack(packed[1:])
    assert back["actual_q"] == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0) and back["robot_mode"] == -1
    assert back["input_int_register_0"] == 11 and back["timestamp"] == 1.5


def test_field_types_of_registers_and_unknowns() -> None:
    assert p.field_type("output_double_register_47") == "DOUBLE"
    assert p.field_type("output_int_register_48") is None
    assert p.field_type("input_bit_register_64") == "BOOL"
    assert p.field_type("no_such_field") is None
    assert p.split_names(b"a,b,,c,") == ["a", "b", "c"]


def test_parse_fault() -> None:
    assert parse_fault("delay=0.3@1.5") == ("delay", 0.3, 1.5)
    assert parse_fault("drop") == ("drop", 0.0, 0.0)


def test_fk_rotation_vector_round_trip() -> None:
    q = np.array([0.3, -1.2, 1.4, -0.9, -1.5, 0.4])
    T = fk_ur5(q)
    pose = tcp_pose(q)
    assert np.allclose(pose[:3], T[:3, 3])
    r = np.array(pose[3:])
    angle = np.linalg.norm(r)
    k = r / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    assert np.allclose(R, T[:3, :3], atol=1e-9)
    assert np.allclose(rotvec_from_matrix(np.eye(3)), 0.0)
    # the UR5 at zero joints: flange at x = -(a2 + a3), y = -d4, z = d1 - d5 (controller base frame)
    assert np.allclose(fk_ur5(np.zeros(6))[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-6)


def test_plant_tracks_servo_target_within_limits() -> None:
    plant = Plant(max_speed_rad_s=1.0, max_accel_rad_s2=10.0)
    q0 = plant.q_rad.copy()
    target = q0 + np.array([0.5, 0, 0, 0, 0, 0])
    speeds = []
    for _ in range(1000):  # 2 s at 500 Hz
        plant.servo(target, 0.05)
        prev = plant.qd_rad_s.copy()
        plant.step(0.002)
        speeds.append(plant.qd_rad_s[0])
        assert abs(plant.qd_rad_s[0] - prev[0]) <= 10.0 * 0.002 + 1e-12
    assert max(speeds) <= 1.0 + 1e-12
    assert abs(plant.q_rad[0] - target[0]) < 1e-3


def test_plant_movej_arrives_and_stop_decelerates() -> None:
    plant = Plant(transport_delay_s=0.005, period_s=0.002)
    target = plant.q_rad + 0.2
    plant.move(target, 1.0, 5.0)
    for _ in range(2000):
        plant.step(0.002)
        if plant.arrived:
            break
    assert plant.arrived and np.allclose(plant.q_rad, target)
    q_servo = plant.q_rad.copy()
    for k in range(100):
        plant.servo(target + 1.0, 0.03, 2000.0)  # the control script re-issues the target every period
        plant.step(0.002)
        if k < 2:  # the transport delay: the law has not seen the target yet
            assert np.allclose(plant.q_rad, q_servo)
    assert np.all(plant.qd_rad_s > 0.5)
    v0 = float(np.max(np.abs(plant.qd_rad_s)))
    plant.stop(10.0)
    steps = 0
    while not plant.at_rest:
        plant.step(0.002)
        steps += 1
    assert steps * 0.002 == pytest.approx(v0 / 10.0, abs=0.005)  # decelerates at the commanded 10 rad/s²


def test_script_parsing_starts_the_control_program() -> None:
    ctl = FakeController(Options())
    rest = ctl._take_programs("def rtde_control():\n  textmsg(1)\n  def inner():\n  end\nend\nstopj(2)\npartial")
    assert rest == "partial"
    assert ctl.runtime_state == 2 and ctl.out_int[0] == 1
    kinds = [e["event"] for e in ctl.events]
    assert kinds == ["script_received", "program_started", "script_line"]


def test_protective_stop_refuses_the_program() -> None:
    ctl = FakeController(Options(protective_stop=True))
    ctl._take_programs("def rtde_control():\nend\n")
    assert ctl.runtime_state == 1 and ctl.events[-1]["event"] == "program_refused"


# ---------------------------------------------------------------- the RTDE server over a raw socket
@pytest.fixture
def controller() -> Iterator[FakeController]:
    ctl = FakeController(Options(host="127.0.0.40", control_port=30140, realtime=False))
    ctl.start()
    yield ctl
    ctl.shutdown()


def _request(sock: socket.socket, kind: int, payload: bytes = b"") -> tuple[int, bytes]:
    sock.sendall(p.message(kind, payload))
    msg = p.read_message(sock)
    assert msg is not None
    return msg


def test_rtde_handshake_recipes_and_stream_rate(controller: FakeController) -> None:
    with socket.create_connection(("127.0.0.40", 30004), timeout=2.0) as s:
        assert _request(s, p.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)) == (ord("V"), b"\x01")
        kind, body = _request(s, p.GET_URCONTROL_VERSION)
        assert kind == ord("v") and struct.unpack(">IIII", body) == (5, 11, 1, 108318)
        kind, body = _request(s, p.SETUP_OUTPUTS, struct.pack(">d", 100.0) + b"timestamp,bogus,")
        assert body[1:] == b"DOUBLE,NOT_FOUND"
        kind, body = _request(s, p.SETUP_OUTPUTS, struct.pack(">d", 100.0) + b"timestamp,actual_q,runtime_state,")
        assert body == b"\x01DOUBLE,VECTOR6D,UINT32"
        kind, body = _request(s, p.SETUP_INPUTS, b"input_int_register_0,input_double_register_0,")
        assert body == b"\x01INT32,DOUBLE"
        with socket.create_connection(("127.0.0.40", 30004), timeout=2.0) as other:  # a second client
            _, body2 = _request(other, p.SETUP_INPUTS, b"input_int_register_0,")
            assert body2 == b"\x00IN_USE"
        assert _request(s, p.START) == (ord("S"), b"\x01")
        recipe = p.Recipe(1, ["timestamp", "actual_q", "runtime_state"], ["DOUBLE", "VECTOR6D", "UINT32"])
        stamps: list[float] = []
        while len(stamps) < 20:
            msg = p.read_message(s)
            assert msg is not None and msg[0] == p.DATA_PACKAGE and msg[1][0] == 1
            values = recipe.unpack(msg[1][1:])
            stamps.append(values["timestamp"])
            assert values["runtime_state"] == 1 and len(values["actual_q"]) == 6
        # 100 Hz requested from a 500 Hz controller: one package every 5 controller ticks (0.01 s)
        assert np.allclose(np.diff(stamps), 0.01, atol=1e-6)
        # an input package reaches the registers
        s.sendall(p.message(p.DATA_PACKAGE, bytes([1]) + struct.pack(">id", 7, 2.5)))
        time.sleep(0.05)
        assert controller.in_int[0] == 7 and controller.in_double[0] == 2.5


def test_dashboard_answers(controller: FakeController) -> None:
    with socket.create_connection(("127.0.0.40", 29999), timeout=2.0) as s:
        f = s.makefile("rw")
        assert f.readline().startswith("Connected: Universal Robots Dashboard Server")
        for line, reply in (("PolyscopeVersion", "URSoftware 5.11.1.108318"), ("is in remote control", "true"),
                            ("robotmode", "Robotmode: RUNNING"), ("safetystatus", "Safetystatus: NORMAL")):
            f.write(line + "\n")
            f.flush()
            assert f.readline().startswith(reply)
