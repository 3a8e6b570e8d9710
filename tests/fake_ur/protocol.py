"""RTDE wire format for the fake controller: message framing, field types and package packing.

Every RTDE message is ``uint16 size`` (header included), ``uint8 type``, payload, all big-endian.
"""

from __future__ import annotations

import re
import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

HEADER = struct.Struct(">HB")

REQUEST_PROTOCOL_VERSION = ord("V")
GET_URCONTROL_VERSION = ord("v")
TEXT_MESSAGE = ord("M")
DATA_PACKAGE = ord("U")
SETUP_OUTPUTS = ord("O")
SETUP_INPUTS = ord("I")
START = ord("S")
PAUSE = ord("P")

# RTDE type name → struct format of one value.
TYPE_FORMATS: dict[str, str] = {
    "BOOL": "?",
    "UINT8": "B",
    "UINT32": "I",
    "UINT64": "Q",
    "INT32": "i",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}

_VECTOR6D = [
    "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q", "actual_qd", "actual_qdd",
    "actual_current", "actual_current_as_torque", "actual_moment", "joint_control_output", "actual_TCP_pose",
    "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed", "joint_temperatures",
    "actual_joint_voltage", "ft_raw_wrench", "payload_inertia", "external_force_torque", "actual_current_window"
]
_VECTOR3D = ["actual_tool_accelerometer", "elbow_position", "elbow_velocity", "payload_cog"]
_DOUBLE = [
    "timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction", "actual_momentum",
    "actual_main_voltage", "actual_robot_voltage", "actual_robot_current", "standard_analog_input0",
    "standard_analog_input1", "standard_analog_output0", "standard_analog_output1", "io_current",
    "tool_analog_input0", "tool_analog_input1", "tool_output_current", "tool_temperature", "tcp_force_scalar",
    "payload", "speed_slider_fraction", "standard_analog_output_0", "standard_analog_output_1",
    "joint_position_deviation_ratio", "collision_detection_ratio"
]
_INT32 = ["robot_mode", "safety_mode", "safety_status", "tool_output_voltage"]
_UINT32 = [
    "runtime_state", "robot_status_bits", "safety_status_bits", "analog_io_types", "tool_mode",
    "tool_analog_input_types", "output_bit_registers0_to_31", "output_bit_registers32_to_63",
    "input_bit_registers0_to_31", "input_bit_registers32_to_63", "speed_slider_mask", "euromap67_input_bits",
    "euromap67_output_bits", "script_control_line"
]
_UINT64 = ["actual_digital_input_bits", "actual_digital_output_bits"]
_UINT8 = [
    "standard_digital_output_mask", "standard_digital_output", "configurable_digital_output_mask",
    "configurable_digital_output", "tool_digital_output_mask", "tool_digital_output", "standard_analog_output_mask",
    "standard_analog_output_type", "tool_output_mode", "tool_digital_output0_mode", "tool_digital_output1_mode"
]

FIELD_TYPES: dict[str, str] = {}
for _names, _type in ((_VECTOR6D, "VECTOR6D"), (_VECTOR3D, "VECTOR3D"), (_DOUBLE, "DOUBLE"), (_INT32, "INT32"),
                      (_UINT32, "UINT32"), (_UINT64, "UINT64"), (_UINT8, "UINT8")):
    for _name in _names:
        FIELD_TYPES[_name] = _type
FIELD_TYPES["joint_mode"] = "VECTOR6INT32"

_REGISTER = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")


def field_type(name: str) -> str | None:
    """The RTDE type of field ``name``, or None when the controller does not know it."""
    if name in FIELD_TYPES:
        return FIELD_TYPES[name]
    m = _REGISTER.match(name)
    if m is None:
        return None
    kind, index = m.group(2), int(m.group(3))
    if kind == "bit":
        return "BOOL" if 64 <= index <= 127 else None
    if index > 47:
        return None
    return "INT32" if kind == "int" else "DOUBLE"


def split_names(payload: bytes) -> list[str]:
    """Comma-separated field names (ur_rtde ends its lists with a comma: empty names are dropped)."""
    return [n.strip() for n in payload.decode("ascii", "replace").split(",") if n.strip()]


@dataclass
class Recipe:
    """One output or input recipe: its id, field names, types and the packed layout."""

    recipe_id: int
    names: list[str]
    types: list[str]
    frequency_hz: float = 0.0

    def __post_init__(self) -> None:
        self.layout = struct.Struct(">" + "".join(TYPE_FORMATS[t] for t in self.types))

    def pack(self, values: dict[str, Any]) -> bytes:
        """Pack the recipe's fields from ``values`` (scalars or sequences), with the recipe id in front."""
        flat: list[Any] = []
        for name, tp in zip(self.names, self.types, strict=True):
            v = values[name]
            if tp.startswith("VECTOR"):
                flat.extend(v)
            elif tp == "BOOL":
                flat.append(bool(v))
            elif tp == "DOUBLE":
                flat.append(float(v))
            else:
                flat.append(int(v))
        return bytes([self.recipe_id]) + self.layout.pack(*flat)

    def unpack(self, body: bytes) -> dict[str, Any]:
        """Field values from a data package body (the recipe id already removed)."""
        flat = list(self.layout.unpack(body[: self.layout.size]))
        out: dict[str, Any] = {}
        i = 0
        for name, tp in zip(self.names, self.types, strict=True):
            n = int(TYPE_FORMATS[tp][0]) if TYPE_FORMATS[tp][0].isdigit() else 1
            out[name] = flat[i] if n == 1 else tuple(flat[i:i + n])
            i += n
        return out


def message(kind: int, payload: bytes = b"") -> bytes:
    """One framed RTDE message."""
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


def recv_exact(sock: socket.socket, n: int) -> bytes | None:
    """Exactly ``n`` bytes from ``sock``, or None when the peer closed."""
    chunks = bytearray()
    while len(chunks) < n:
        part = sock.recv(n - len(chunks))
        if not part:
            return None
        chunks += part
    return bytes(chunks)


def read_message(sock: socket.socket) -> tuple[int, bytes] | None:
    """The next (type, payload), or None when the peer closed."""
    head = recv_exact(sock, HEADER.size)
    if head is None:
        return None
    size, kind = HEADER.unpack(head)
    body = recv_exact(sock, size - HEADER.size) if size > HEADER.size else b""
    if body is None:
        return None
    return kind, body


def types_reply(recipe_id: int, types: Sequence[str]) -> bytes:
    """The payload answering a setup request: recipe id + comma-separated types."""
    return bytes([recipe_id]) + ",".join(types).encode("ascii")
