"""A fake Dynamixel bus on a pseudo-terminal: X-series motors that answer
Protocol 2.0 (ping, read, write, sync read, sync write, reboot, hardware-error
bits) with first-order position dynamics, in their own process. The LEAP
driver talks to it through dynamixel-sdk exactly as to the real hand:

    bus = FakeDynamixelBus(ids=range(16)); bus.start()
    driver = LeapHandDriver(config, port=bus.port) ...
    bus.inject("silent", motor=5)      # fault injection from the test
    bus.stop()

Faults: "crc" (the next status packet goes out with a corrupted CRC),
"silent" (a motor stops answering), "overload" (sets the overload bit, as a
stalled motor does), "disconnect" (the bus process closes the port).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import select
import struct
import time
import tty

from drivers import dynamixel_protocol as dx

MODEL_XC330 = 1200


class _Motor:
    def __init__(self, motor_id: int, position: int = 2048):
        self.table = bytearray(256)
        self.id = motor_id
        self._set(dx.MODEL_NUMBER, MODEL_XC330)
        self._set(dx.ID, motor_id)
        self._set(dx.OPERATING_MODE, 3)
        self._set(dx.GOAL_CURRENT, 1193)
        self._set(dx.POSITION_P_GAIN, 800)
        self._set(dx.PRESENT_TEMPERATURE, 31)
        self.position = float(position)
        self.velocity = 0.0
        self._set(dx.GOAL_POSITION, position)
        self._write_state(0.0)
        self.silent = False

    def _get(self, field: tuple[int, int], signed: bool = False) -> int:
        address, size = field
        return int.from_bytes(self.table[address:address + size], "little", signed=signed)

    def _set(self, field: tuple[int, int], value: int) -> None:
        address, size = field
        self.table[address:address + size] = int(value).to_bytes(size, "little", signed=value < 0)

    def step(self, dt: float) -> None:
        """First-order tracking of the goal when torque is on (time constant 30 ms), speed-capped."""
        current = 0.0
        if self._get(dx.TORQUE_ENABLE):
            error = self._get(dx.GOAL_POSITION, signed=True) - self.position
            move = error * (1.0 - math.exp(-dt / 0.03))
            cap = 6.0 * dx.TICKS_PER_REV / (2 * math.pi) * dt  # 6 rad/s
            move = max(-cap, min(cap, move))
            self.velocity = move / dt if dt > 0 else 0.0
            self.position += move
            current = max(-1.0, min(1.0, error / 200.0)) * self._get(dx.GOAL_CURRENT)
        else:
            self.velocity = 0.0
        self._write_state(current)

    def _write_state(self, current: float) -> None:
        self._set(dx.PRESENT_POSITION, int(round(self.position)))
        self._set(dx.PRESENT_VELOCITY, int(round(self.velocity * 60.0 / dx.TICKS_PER_REV / dx.VELOCITY_UNIT_RPM)))
        self._set(dx.PRESENT_CURRENT, int(round(current)))

    def read(self, address: int, length: int) -> bytes:
        return bytes(self.table[address:address + length])

    def write(self, address: int, data: bytes) -> int:
        """Returns the status error byte (0: accepted)."""
        torque_on = self._get(dx.TORQUE_ENABLE)
        eeprom = address < dx.TORQUE_ENABLE[0]
        if eeprom and torque_on:
            return 0x07  # access error: EEPROM is locked while torque is on
        self.table[address:address + len(data)] = data
        return 0

    @property
    def error_byte(self) -> int:
        return dx.ALERT if self._get(dx.HARDWARE_ERROR) else 0

    def set_hardware_error(self, bit: int) -> None:
        self._set(dx.HARDWARE_ERROR, self._get(dx.HARDWARE_ERROR) | 1 << bit)
        self._set(dx.TORQUE_ENABLE, 0)  # a hardware error switches torque off, as the real motors do

    def reboot(self) -> None:
        self._set(dx.HARDWARE_ERROR, 0)
        self._set(dx.TORQUE_ENABLE, 0)


def _serve(master: int, ids: list[int], commands) -> None:
    motors = {i: _Motor(i) for i in ids}
    parser = dx.Parser()
    corrupt_next = False
    last = time.monotonic()

    def send(data: bytes) -> None:
        nonlocal corrupt_next
        if corrupt_next:
            data = data[:-1] + bytes([data[-1] ^ 0xFF])
            corrupt_next = False
        os.write(master, data)

    commands.send(("ready", None))  # the port is served from here on: the test may connect
    while True:
        while commands.poll():
            kind, motor = commands.recv()
            if kind == "stop":
                return
            if kind == "disconnect":
                os.close(master)
                return
            if kind == "crc":
                corrupt_next = True
            elif kind == "silent":
                motors[motor].silent = True
            elif kind == "overload":
                motors[motor].set_hardware_error(dx.HW_OVERLOAD)
            elif kind == "overheating":  # the motor's temperature limit: it latches the bit and drops torque
                motors[motor].set_hardware_error(dx.HW_OVERHEATING)
            elif kind == "goal":  # where a motor is (teleport, for tests of the mapping)
                motor_id, ticks = motor
                motors[motor_id].position = float(ticks)
                motors[motor_id]._set(dx.GOAL_POSITION, ticks)
                motors[motor_id]._write_state(0.0)
        ready, _, _ = select.select([master], [], [], 0.005)
        now = time.monotonic()
        for m in motors.values():
            m.step(now - last)
        last = now
        if not ready:
            continue
        try:
            data = os.read(master, 4096)
        except OSError:
            return
        for item in parser.feed(data):
            if item == "crc_error":
                continue  # a motor ignores a packet it cannot trust
            motor_id, instruction, params = item
            _handle(motors, motor_id, instruction, params, send)


def _handle(motors: dict, motor_id: int, instruction: int, params: bytes, send) -> None:
    if instruction == dx.SYNC_READ:  # every addressed motor answers in turn; one write for the lot
        address, length = struct.unpack_from("<HH", params)
        replies = [dx.status(t, motors[t].error_byte, motors[t].read(address, length)) for t in params[4:]
                   if t in motors and not motors[t].silent]
        if replies:
            send(b"".join(replies))
        return
    if instruction == dx.SYNC_WRITE:
        address, length = struct.unpack_from("<HH", params)
        body = params[4:]
        for k in range(0, len(body), length + 1):
            m = motors.get(body[k])
            if m is not None and not m.silent:
                m.write(address, body[k + 1:k + 1 + length])
        return
    m = motors.get(motor_id)
    if m is None or m.silent:
        return
    if instruction == dx.PING:
        send(dx.status(motor_id, m.error_byte, struct.pack("<HB", MODEL_XC330, 52)))
    elif instruction == dx.READ:
        address, length = struct.unpack_from("<HH", params)
        send(dx.status(motor_id, m.error_byte, m.read(address, length)))
    elif instruction == dx.WRITE:
        address = struct.unpack_from("<H", params)[0]
        error = m.write(address, params[2:])
        send(dx.status(motor_id, error | m.error_byte))
    elif instruction == dx.REBOOT:
        send(dx.status(motor_id, 0))
        m.reboot()
    else:
        send(dx.status(motor_id, 0x02))  # instruction error


class FakeDynamixelBus:
    def __init__(self, ids=range(16)):
        self.ids = list(ids)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._commands, child = mp.get_context("fork").Pipe()
        self._process = mp.get_context("fork").Process(target=_serve, args=(self._master, self.ids, child),
                                                       daemon=True)

    def start(self) -> FakeDynamixelBus:
        self._process.start()
        os.close(self._master)  # the bus process owns it now: when it closes it, the port is gone
        # a driver that connects before the bus process serves loses its first packets (on a loaded machine
        # all of its retries): wait for the bus to say it is up
        if not self._commands.poll(30.0) or self._commands.recv()[0] != "ready":
            raise RuntimeError("the fake Dynamixel bus did not start")
        return self

    def inject(self, fault: str, motor: int | tuple | None = None) -> None:
        self._commands.send((fault, motor))

    def stop(self) -> None:
        if self._process.is_alive():
            self._commands.send(("stop", None))
            self._process.join(2.0)
            if self._process.is_alive():
                self._process.kill()
        try:
            os.close(self._slave)
        except OSError:
            pass

    def __enter__(self) -> FakeDynamixelBus:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
