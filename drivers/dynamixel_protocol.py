"""Dynamixel Protocol 2.0 framing (the part both ends of a bus share): CRC-16,
byte stuffing, instruction and status packets; and the X-series control-table
addresses the LEAP hand uses. The driver talks through `dynamixel-sdk`; the
fake bus (drivers/fake_dynamixel.py) answers with these functions.
"""

from __future__ import annotations

HEADER = b"\xff\xff\xfd\x00"

# instructions
PING, READ, WRITE, REBOOT, STATUS, SYNC_READ, SYNC_WRITE = 0x01, 0x02, 0x03, 0x08, 0x55, 0x82, 0x83

# X-series control table (XC330 / XM430 as in the LEAP hand): address, size
MODEL_NUMBER = (0, 2)
ID = (7, 1)
OPERATING_MODE = (11, 1)
TORQUE_ENABLE = (64, 1)
HARDWARE_ERROR = (70, 1)
POSITION_D_GAIN = (80, 2)
POSITION_I_GAIN = (82, 2)
POSITION_P_GAIN = (84, 2)
GOAL_CURRENT = (102, 2)
GOAL_POSITION = (116, 4)
PRESENT_CURRENT = (126, 2)
PRESENT_VELOCITY = (128, 4)
PRESENT_POSITION = (132, 4)
PRESENT_TEMPERATURE = (146, 1)
STATE_BLOCK = (126, 10)
"""Present current, velocity and position: one sync read per cycle."""

CURRENT_BASED_POSITION = 5

# hardware error status bits
HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_ENCODER, HW_ELECTRICAL_SHOCK, HW_OVERLOAD = 0, 2, 3, 4, 5
HARDWARE_ERRORS = {HW_INPUT_VOLTAGE: "input_voltage", HW_OVERHEATING: "overheating", HW_ENCODER: "motor_encoder",
                   HW_ELECTRICAL_SHOCK: "electrical_shock", HW_OVERLOAD: "overload"}
ALERT = 0x80
"""Status packet error byte: a hardware error is active."""

TICKS_PER_REV = 4096
CURRENT_UNIT_MA = 1.0
"""XC330: 1 mA per unit (XM430: 2.69 mA)."""
VELOCITY_UNIT_RPM = 0.229


def crc16(data: bytes) -> int:
    """CRC-16/BUYPASS (poly 0x8005, init 0, not reflected), over the packet from the header on."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """FF FF FD inside a packet is followed by an extra FD, so it never reads as a header."""
    out, i = bytearray(), 0
    while i < len(body):
        if body[i:i + 3] == b"\xff\xff\xfd":
            out += b"\xff\xff\xfd\xfd"
            i += 3
        else:
            out.append(body[i])
            i += 1
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    return body.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def packet(motor_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet (instruction, or status with instruction=STATUS and params=[error, data...])."""
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2  # instruction and params (stuffed) + CRC
    head = HEADER + bytes([motor_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def status(motor_id: int, error: int = 0, data: bytes = b"") -> bytes:
    return packet(motor_id, STATUS, bytes([error]) + data)


class Parser:
    """Splits a byte stream into packets: (id, instruction, params) or a CRC error marker."""

    def __init__(self):
        self.buffer = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, int, bytes] | str]:
        self.buffer += data
        out = []
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                del self.buffer[:-3]
                return out
            del self.buffer[:start]
            if len(self.buffer) < 7:
                return out
            length = self.buffer[5] | self.buffer[6] << 8
            total = 7 + length
            if len(self.buffer) < total:
                return out
            raw = bytes(self.buffer[:total])
            del self.buffer[:total]
            if crc16(raw[:-2]) != (raw[-2] | raw[-1] << 8):
                out.append("crc_error")
                continue
            body = unstuff(raw[7:-2])
            out.append((raw[4], body[0], body[1:]))
