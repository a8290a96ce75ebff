"""The RTDE wire format (protocol version 2): package headers, recipes' variable types, data packing.

Every RTDE package is ``uint16 size`` (header included), ``uint8 type``, then the payload,
all big-endian (Universal Robots, "Real-Time Data Exchange (RTDE) Guide"):

====  ===================================  ==========================================================
type  package                              payload (request → reply)
====  ===================================  ==========================================================
V     request protocol version             uint16 version → uint8 accepted
v     get URControl version                (none) → uint32 major, minor, bugfix, build
M     text message                         uint8 length, text, uint8 length, source, uint8 level
O     control package setup outputs        double frequency, names "a,b,…" → uint8 recipe id, types
I     control package setup inputs         names "a,b,…" → uint8 recipe id, types ("IN_USE" if taken)
S     control package start                (none) → uint8 accepted
P     control package pause                (none) → uint8 accepted
U     data package                         uint8 recipe id, the recipe's values in order
====  ===================================  ==========================================================

Examples
--------
>>> pkg = pack_package(REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2))
>>> pkg.hex()
'0005560002'
>>> types = ["DOUBLE", "VECTOR6D", "UINT32"]
>>> payload = pack_values(types, [1.5, [0.0] * 6, 3])
>>> unpack_values(types, payload)[0], unpack_values(types, payload)[2]
(1.5, 3)
>>> variable_type("output_int_register_12"), variable_type("actual_q"), variable_type("no_such")
('INT32', 'VECTOR6D', 'NOT_FOUND')
"""

from __future__ import annotations

import re
import struct

REQUEST_PROTOCOL_VERSION = ord("V")
GET_URCONTROL_VERSION = ord("v")
TEXT_MESSAGE = ord("M")
DATA_PACKAGE = ord("U")
SETUP_OUTPUTS = ord("O")
SETUP_INPUTS = ord("I")
START = ord("S")
PAUSE = ord("P")

HEADER = struct.Struct(">HB")

#: struct format of each RTDE type
FORMATS = {
    "BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
    "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
}

#: controller outputs by name (the RTDE guide's table, the part a client of scopepilot's kind reads)
OUTPUTS = {
    "timestamp": "DOUBLE", "target_q": "VECTOR6D", "target_qd": "VECTOR6D", "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D", "target_moment": "VECTOR6D", "actual_q": "VECTOR6D", "actual_qd": "VECTOR6D",
    "actual_current": "VECTOR6D", "actual_current_window": "VECTOR6D", "joint_control_output": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D", "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D", "target_TCP_speed": "VECTOR6D", "actual_digital_input_bits": "UINT64",
    "joint_temperatures": "VECTOR6D", "actual_execution_time": "DOUBLE", "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "actual_joint_voltage": "VECTOR6D", "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32", "safety_status_bits": "UINT32", "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "io_current": "DOUBLE", "euromap67_input_bits": "UINT32",
    "euromap67_output_bits": "UINT32", "euromap67_24V_voltage": "DOUBLE", "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32", "tool_analog_input_types": "UINT32", "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE", "tool_output_voltage": "INT32", "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE", "tcp_force_scalar": "DOUBLE", "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32", "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32", "tool_output_mode": "UINT8", "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8", "payload": "DOUBLE", "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D", "script_control_line": "UINT32", "ft_raw_wrench": "VECTOR6D",
    "joint_position_deviation_ratio": "DOUBLE", "collision_detection_ratio": "DOUBLE",
    "time_scale_source": "UINT32", "target_current_window": "VECTOR6D",
}

#: controller inputs a client may write, besides the registers
INPUTS = {
    "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE", "standard_digital_output_mask": "UINT8",
    "standard_digital_output": "UINT8", "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8", "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": "VECTOR6D",
}

_REGISTER = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")
_REGISTER_TYPE = {"int": "INT32", "double": "DOUBLE", "bit": "BOOL"}


def register_type(name: str) -> str | None:
    """The type of a general-purpose register (``input_int_register_0`` …), or ``None``."""
    m = _REGISTER.match(name)
    if m is None:
        return None
    kind, index = m.group(2), int(m.group(3))
    if kind == "bit":
        return "BOOL" if 64 <= index <= 127 else None
    return _REGISTER_TYPE[kind] if 0 <= index <= 47 else None


def variable_type(name: str, *, inputs: bool = False) -> str:
    """The RTDE type of an output (or, with ``inputs``, an input) variable; ``NOT_FOUND`` when unknown."""
    t = register_type(name)
    if t is not None and name.startswith("input_" if inputs else ("input_", "output_")):
        return t
    table = INPUTS if inputs else OUTPUTS
    return table.get(name, "NOT_FOUND")


def value_count(t: str) -> int:
    """How many numbers a value of RTDE type ``t`` packs (a vector's length, else 1)."""
    return int(t[6]) if t.startswith("VECTOR") else 1


def recipe_struct(types: list[str]) -> struct.Struct:
    """The big-endian layout of a recipe's values (vectors flattened)."""
    return struct.Struct(">" + "".join(FORMATS[t] for t in types))


def pack_package(kind: int, payload: bytes = b"") -> bytes:
    """One package: header (size, type) and payload."""
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


def pack_values(types: list[str], values: list) -> bytes:
    """The values of a recipe in order (vectors as sequences), packed big-endian."""
    flat = []
    for t, v in zip(types, values):
        if t.startswith("VECTOR"):
            flat.extend(v)
        else:
            flat.append(v)
    return recipe_struct(types).pack(*flat)


def unpack_values(types: list[str], payload: bytes) -> list:
    """The inverse of :func:`pack_values` (vectors as lists)."""
    flat = list(recipe_struct(types).unpack(payload))
    out = []
    for t in types:
        if t.startswith("VECTOR"):
            n = value_count(t)
            out.append(flat[:n])
            del flat[:n]
        else:
            out.append(flat.pop(0))
    return out


def text_message(text: str, source: str = "URControl", level: int = 1) -> bytes:
    """A text message package (RTDE v2: lengths as uint8)."""
    t, s = text.encode()[:255], source.encode()[:255]
    return pack_package(TEXT_MESSAGE, bytes([len(t)]) + t + bytes([len(s)]) + s + bytes([level]))


__all__ = ["REQUEST_PROTOCOL_VERSION", "GET_URCONTROL_VERSION", "TEXT_MESSAGE", "DATA_PACKAGE", "SETUP_OUTPUTS",
           "SETUP_INPUTS", "START", "PAUSE", "HEADER", "FORMATS", "OUTPUTS", "INPUTS", "register_type",
           "variable_type", "value_count", "recipe_struct", "pack_package", "pack_values", "unpack_values", "text_message"]
