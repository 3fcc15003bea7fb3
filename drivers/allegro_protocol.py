"""Allegro Hand V4 CAN protocol (CAN protocol v4.0, 1 Mbit/s, standard ids):
the arbitration id is the command shifted left by 2; fingers 0-3 add their
index to the command. Positions are asked for with remote frames and come back
as 4 x int16 per finger; torques go out as 4 x int16 PWM per finger, +-1200
being full scale."""

from __future__ import annotations

import math
import struct

SYSTEM_ON, SYSTEM_OFF = 0x40, 0x41
SET_TORQUE = 0x60
"""+ finger"""
SET_PERIOD = 0x81
"""4 x uint16 ms: joint positions, IMU, temperatures, status broadcast periods (0 = answer requests only)"""
HAND_INFO = 0x80
FINGER_POSE = 0x20
"""+ finger; remote request"""
TEMPERATURE = 0x38
"""+ finger; remote request; 4 x uint8 deg C"""

PWM_FULL_SCALE = 1200
POSITION_UNIT = math.radians(333.0 / 65536.0)
"""rad per position count"""

# HAND_INFO status bits
STATUS_MOTOR_ON, STATUS_JOINT_TEMP_FAULT, STATUS_TEMP_THROTTLE, STATUS_JOINT_COMM_FAULT, STATUS_PALM_TEMP_FAULT = (
    0x01, 0x02, 0x04, 0x08, 0x10)
STATUS_FAULTS = {STATUS_JOINT_TEMP_FAULT: "joint_overheat", STATUS_TEMP_THROTTLE: "temperature_throttle",
                 STATUS_JOINT_COMM_FAULT: "joint_communication", STATUS_PALM_TEMP_FAULT: "palm_overheat"}


def can_id(command: int, finger: int = 0) -> int:
    return (command + finger) << 2


def command_of(arbitration_id: int) -> int:
    return arbitration_id >> 2


def encode_torques(normalised: list[float]) -> bytes:
    """4 torques in [-1, 1] -> the SET_TORQUE payload."""
    return struct.pack("<4h", *(int(round(max(-1.0, min(1.0, t)) * PWM_FULL_SCALE)) for t in normalised))


def decode_torques(data: bytes) -> list[float]:
    return [v / PWM_FULL_SCALE for v in struct.unpack("<4h", data)]


def encode_positions(radians: list[float]) -> bytes:
    return struct.pack("<4h", *(int(round(max(-32768, min(32767, q / POSITION_UNIT)))) for q in radians))


def decode_positions(data: bytes) -> list[float]:
    return [v * POSITION_UNIT for v in struct.unpack("<4h", data)]


def encode_info(hardware: int, firmware: int, left: bool, palm_temperature: int, status: int) -> bytes:
    return struct.pack("<hhbBB", hardware, firmware, int(left), palm_temperature, status)


def decode_info(data: bytes) -> dict:
    hardware, firmware, left, palm, status = struct.unpack("<hhbBB", data)
    return {"hardware": hardware, "firmware": firmware, "left": bool(left), "palm_temperature": palm,
            "status": status, "motor_on": bool(status & STATUS_MOTOR_ON),
            "faults": [name for bit, name in STATUS_FAULTS.items() if status & bit]}
