"""A fake Allegro Hand V4 on a python-can bus (the `virtual` interface in one
process, `udp_multicast` across processes): it answers position, temperature
and info requests and integrates the torques it is sent (an overdamped finger:
joint speed proportional to torque) while its motors are on.

    hand = FakeAllegro(channel="allegro").start()
    hand.inject("silent")          # stops answering (a cable pulled)
    hand.inject("overheat")        # the status reports a joint temperature fault
"""

from __future__ import annotations

import threading
import time

import can

from drivers import allegro_protocol as ap


class FakeAllegro:
    def __init__(self, channel: str = "allegro", interface: str = "virtual", speed_per_torque: float = 8.0,
                 positions: list[float] | None = None):
        self.bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self.positions = list(positions) if positions is not None else [0.0] * 16
        self.torques = [0.0] * 16
        self.motor_on = False
        self.silent = False
        self.status_faults = 0
        self.speed_per_torque = speed_per_torque  # rad/s at full torque
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-allegro", daemon=True)
        self._last = time.monotonic()
        self.torque_frames = 0

    def start(self) -> FakeAllegro:
        self._thread.start()
        return self

    def inject(self, fault: str) -> None:
        if fault == "silent":
            self.silent = True
        elif fault == "overheat":
            self.status_faults |= ap.STATUS_JOINT_TEMP_FAULT

    def _integrate(self) -> None:
        now = time.monotonic()
        dt, self._last = now - self._last, now
        if self.motor_on:
            self.positions = [q + self.speed_per_torque * t * dt for q, t in zip(self.positions, self.torques)]

    def _reply(self, command: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=ap.can_id(command), data=data, is_extended_id=False))

    def _serve(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.01)
            self._integrate()
            if msg is None or self.silent:
                continue
            command = ap.command_of(msg.arbitration_id)
            if msg.is_remote_frame:
                if ap.FINGER_POSE <= command < ap.FINGER_POSE + 4:
                    f = command - ap.FINGER_POSE
                    self._reply(command, ap.encode_positions(self.positions[4 * f:4 * f + 4]))
                elif ap.TEMPERATURE <= command < ap.TEMPERATURE + 4:
                    self._reply(command, bytes([35, 35, 36, 34]))
                elif command == ap.HAND_INFO:
                    status = (ap.STATUS_MOTOR_ON if self.motor_on else 0) | self.status_faults
                    self._reply(command, ap.encode_info(0x0400, 0x0402, False, 33, status))
            elif command == ap.SYSTEM_ON:
                self.motor_on = True
            elif command == ap.SYSTEM_OFF:
                self.motor_on = False
                self.torques = [0.0] * 16
            elif ap.SET_TORQUE <= command < ap.SET_TORQUE + 4:
                f = command - ap.SET_TORQUE
                self.torques[4 * f:4 * f + 4] = ap.decode_torques(bytes(msg.data))
                self.torque_frames += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.bus.shutdown()

    def __enter__(self) -> FakeAllegro:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
