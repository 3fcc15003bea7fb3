"""The LEAP hand: 16 Dynamixel X-series motors on one USB serial bus, Protocol
2.0 through `dynamixel-sdk`, current-based position control.

Per cycle: one sync write of the 16 goal positions and one sync read of
present current, velocity and position (a single 10-byte block). Joint
mapping (config `driver:` section): motor = offset + direction * joint, in
radians, 4096 ticks per turn; the LEAP convention is 180 deg (2048) = flat =
joint 0.

Never stale without saying so: a motor that misses a read keeps its last
values flagged `stale:<joint>`; it is retried (individually) within a bounded
budget, then declared `not_responding:<joint>`, dropped from the sync read
and the hand holds. Hardware-error bits (overload, overheating, ...) are read
every `hardware_error_every` cycles and reported as `<error>:<joint>`; a
faulted motor comes back only by an explicit `reboot(joint)`. A lost port is
the fault `port_lost`. No exception escapes `read_state` or `command`.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.driver_interfaces import JointDriver
from core.messages import JointState, JointTargets
from core.robots.config import RobotConfig
from core.robots.limits import JointLimits
from core.safety import CommandError, CommandGuard, SafetyConfig
from drivers import dynamixel_protocol as dx

log = logging.getLogger(__name__)

SIDE_JOINTS = ("0", "4", "8")


@dataclass(frozen=True)
class LeapDriverConfig:
    port: str = "/dev/ttyUSB0"
    baudrate: int = 4_000_000
    p_gain: int = 600
    i_gain: int = 0
    d_gain: int = 200
    side_gain_scale: float = 0.75
    """The side-to-side (abduction) joints run softer: P and D x 0.75."""
    goal_current_ma: float = 350.0
    """Conservative; the LEAP authors' "full" setting is 550 mA (hand in good condition, short grasps)."""
    read_retries: int = 2
    """Individual re-reads of a motor that missed the sync read, per cycle."""
    missed_cycles_limit: int = 3
    """Consecutive cycles a motor may miss before it is declared not responding."""
    hardware_error_every: int = 10
    safety: SafetyConfig = field(default_factory=SafetyConfig)


def latency_timer_ms(port: str) -> int | None:
    """The FTDI USB-serial latency timer of `port` (Linux sysfs), or None when it has none (a pty, not FTDI)."""
    name = Path(os.path.realpath(port)).name
    path = Path("/sys/bus/usb-serial/devices") / name / "latency_timer"
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


LATENCY_ADVICE = ('the USB-serial latency timer is {ms} ms (Linux default 16): 100 Hz needs 1 ms. Set it with a '
                  'udev rule, e.g. /etc/udev/rules.d/99-leap.rules: ACTION=="add", SUBSYSTEM=="usb-serial", '
                  'DRIVER=="ftdi_sio", ATTR{{latency_timer}}="1"')


class LeapHandDriver(JointDriver):
    def __init__(self, robot: RobotConfig, config: LeapDriverConfig = LeapDriverConfig()):
        if robot.kind != "hand":
            raise ValueError(f"{robot.name} is not a hand")
        self.robot, self.config = robot, config
        self.joint_names = tuple(robot.joint_names)
        mapping = robot.driver
        missing = [n for n in self.joint_names if n not in mapping.device_ids]
        if missing:
            raise ValueError(f"{robot.source}: driver.device_ids lacks joints {missing}")
        self.ids = [mapping.device_ids[n] for n in self.joint_names]
        self.offsets = np.array([mapping.offsets.get(n, 0.0) for n in self.joint_names])
        self.directions = np.array([mapping.directions.get(n, 1) for n in self.joint_names], dtype=float)
        self.guard = CommandGuard(JointLimits.from_joints(robot.joints), config.safety)
        self.faults: dict[str, str] = {}
        """fault name -> detail, active until cleared (reboot) or reconnect."""
        self._position = np.zeros(len(self.ids))
        self._velocity = np.zeros(len(self.ids))
        self._current = np.zeros(len(self.ids))
        self._missed = np.zeros(len(self.ids), dtype=int)
        self._responding = np.ones(len(self.ids), dtype=bool)
        self._last_targets: np.ndarray | None = None
        self._cycle = 0
        self.port = self.packets = None

    # --- units ---
    def to_ticks(self, joints: np.ndarray) -> np.ndarray:
        motor = self.offsets + self.directions * np.asarray(joints, dtype=float)
        return np.round(motor * dx.TICKS_PER_REV / (2 * math.pi)).astype(np.int64)

    def from_ticks(self, ticks: np.ndarray) -> np.ndarray:
        motor = np.asarray(ticks, dtype=float) * 2 * math.pi / dx.TICKS_PER_REV
        return (motor - self.offsets) / self.directions

    # --- bus helpers ---
    def _write(self, motor_id: int, field_: tuple[int, int], value: int) -> None:
        address, size = field_
        writer = {1: self.packets.write1ByteTxRx, 2: self.packets.write2ByteTxRx, 4: self.packets.write4ByteTxRx}[size]
        for _ in range(3):  # a status packet that comes late is retried, not taken for the next one's
            result, error = writer(self.port, motor_id, address, int(value))
            if result == dx_sdk().COMM_SUCCESS:
                break
            self.port.clearPort()
        if result != dx_sdk().COMM_SUCCESS or error & 0x7F:
            raise ConnectionError(f"motor {motor_id}: write of address {address} failed "
                                  f"({self.packets.getTxRxResult(result)}, error byte {error:#x})")

    def _sync_write(self, field_: tuple[int, int], values) -> bool:
        sdk = dx_sdk()
        address, size = field_
        group = sdk.GroupSyncWrite(self.port, self.packets, address, size)
        for motor_id, value, ok in zip(self.ids, values, self._responding):
            if ok:
                group.addParam(motor_id, int(value).to_bytes(size, "little", signed=int(value) < 0))
        return group.txPacket() == sdk.COMM_SUCCESS

    def _ping(self, motor_id: int, attempts: int = 3) -> bool:
        sdk = dx_sdk()
        for _ in range(attempts):
            if self.packets.ping(self.port, motor_id)[1] == sdk.COMM_SUCCESS:
                return True
            self.port.clearPort()  # a late answer must not be taken for the next one
        return False

    def connect(self) -> None:
        sdk = dx_sdk()
        self.port = sdk.PortHandler(self.config.port)
        self.packets = sdk.PacketHandler(2.0)
        if not self.port.openPort():
            raise ConnectionError(f"cannot open {self.config.port}")
        if not self.port.setBaudRate(self.config.baudrate):
            raise ConnectionError(f"{self.config.port}: baud rate {self.config.baudrate} refused")
        latency = latency_timer_ms(self.config.port)
        if latency is not None and latency > 1:
            log.warning(LATENCY_ADVICE.format(ms=latency))
        absent = [i for i in self.ids if not self._ping(i)]
        if absent:
            self.port.closePort()
            raise ConnectionError(f"motors {absent} do not answer on {self.config.port}")
        current = int(round(self.config.goal_current_ma / dx.CURRENT_UNIT_MA))
        for name, motor_id in zip(self.joint_names, self.ids):
            scale = self.config.side_gain_scale if name in SIDE_JOINTS else 1.0
            self._write(motor_id, dx.TORQUE_ENABLE, 0)  # EEPROM (operating mode) is writable only with torque off
            self._write(motor_id, dx.OPERATING_MODE, dx.CURRENT_BASED_POSITION)
            self._write(motor_id, dx.POSITION_P_GAIN, round(self.config.p_gain * scale))
            self._write(motor_id, dx.POSITION_I_GAIN, self.config.i_gain)
            self._write(motor_id, dx.POSITION_D_GAIN, round(self.config.d_gain * scale))
            self._write(motor_id, dx.GOAL_CURRENT, current)
        self.faults.clear()
        self._responding[:] = True
        self._missed[:] = 0
        self._read_block()
        if not self._sync_write(dx.GOAL_POSITION, self.to_ticks(self._position)):  # hold where it is, then power up
            raise ConnectionError("goal positions could not be written")
        for motor_id in self.ids:
            self._write(motor_id, dx.TORQUE_ENABLE, 1)
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def probe(self) -> dict:
        """Open the bus, ping every motor and read its state without writing anything (`deploy drivers check`)."""
        sdk = dx_sdk()
        self.port = sdk.PortHandler(self.config.port)
        self.packets = sdk.PacketHandler(2.0)
        if not self.port.openPort() or not self.port.setBaudRate(self.config.baudrate):
            raise ConnectionError(f"cannot open {self.config.port} at {self.config.baudrate} baud")
        try:
            report = {"port": self.config.port, "latency_timer_ms": latency_timer_ms(self.config.port), "motors": {}}
            fresh = self._read_block()
            for k, (name, motor_id) in enumerate(zip(self.joint_names, self.ids)):
                model, result, _ = self.packets.read2ByteTxRx(self.port, motor_id, dx.MODEL_NUMBER[0])
                mode, _, _ = self.packets.read1ByteTxRx(self.port, motor_id, dx.OPERATING_MODE[0])
                torque, _, _ = self.packets.read1ByteTxRx(self.port, motor_id, dx.TORQUE_ENABLE[0])
                error, _, _ = self.packets.read1ByteTxRx(self.port, motor_id, dx.HARDWARE_ERROR[0])
                report["motors"][name] = dict(
                    id=motor_id, answers=bool(fresh[k]) and result == sdk.COMM_SUCCESS, model=model,
                    operating_mode=mode, torque=bool(torque), joint_rad=float(self._position[k]),
                    current_ma=float(self._current[k]),
                    hardware_errors=[e for b, e in dx.HARDWARE_ERRORS.items() if error & (1 << b)])
            return report
        finally:
            self.port.closePort()
            self.port = None

    def _sync_read(self, field_: tuple[int, int]):
        """One sync read of `field_` from every responding motor; the SDK group holds the answers."""
        group = dx_sdk().GroupSyncRead(self.port, self.packets, *field_)
        for motor_id, ok in zip(self.ids, self._responding):
            if ok:
                group.addParam(motor_id)
        group.txRxPacket()
        return group

    def _read_block(self) -> np.ndarray:
        """One sync read of current, velocity and position; returns which motors answered this cycle."""
        sdk = dx_sdk()
        address, length = dx.STATE_BLOCK
        group = self._sync_read(dx.STATE_BLOCK)
        fresh = np.zeros(len(self.ids), dtype=bool)
        for k, motor_id in enumerate(self.ids):
            data = None
            if self._responding[k] and group.isAvailable(motor_id, address, length):
                data = b"".join(group.getData(motor_id, a, n).to_bytes(n, "little")
                                for a, n in (dx.PRESENT_CURRENT, dx.PRESENT_VELOCITY, dx.PRESENT_POSITION))
            else:
                self.port.clearPort()  # the sync read stops at the first silent motor: the rest re-read alone
                for _ in range(self.config.read_retries):
                    raw, result, _ = self.packets.readTxRx(self.port, motor_id, address, length)
                    if result == sdk.COMM_SUCCESS:
                        data = bytes(raw)
                        break
            if data is not None:
                self._current[k] = int.from_bytes(data[0:2], "little", signed=True) * dx.CURRENT_UNIT_MA
                velocity = int.from_bytes(data[2:6], "little", signed=True) * dx.VELOCITY_UNIT_RPM * 2 * math.pi / 60
                self._velocity[k] = velocity / self.directions[k]
                motor = int.from_bytes(data[6:10], "little", signed=True) * 2 * math.pi / dx.TICKS_PER_REV
                self._position[k] = (motor - self.offsets[k]) / self.directions[k]
                fresh[k] = True
        return fresh

    def _hardware_errors(self) -> None:
        address, length = dx.HARDWARE_ERROR
        group = self._sync_read(dx.HARDWARE_ERROR)
        for name, motor_id, ok in zip(self.joint_names, self.ids, self._responding):
            if ok and group.isAvailable(motor_id, address, length):
                bits = group.getData(motor_id, address, length)
                for bit, error in dx.HARDWARE_ERRORS.items():
                    if bits & (1 << bit):
                        self._fault(f"{error}:{name}", f"motor {motor_id} reports {error} (torque is off)")

    def _fault(self, name: str, detail: str) -> None:
        if name not in self.faults:
            log.error("LEAP hand fault %s: %s", name, detail)
            self.faults[name] = detail

    def read_state(self) -> JointState:
        stale: list[str] = []
        if "port_lost" not in self.faults:
            try:
                fresh = self._read_block()
                self._cycle += 1
                if self._cycle % self.config.hardware_error_every == 0:
                    self._hardware_errors()
                for k, name in enumerate(self.joint_names):
                    self._missed[k] = 0 if fresh[k] else self._missed[k] + 1
                    if not fresh[k]:
                        stale.append(f"stale:{name}")
                    if self._missed[k] >= self.config.missed_cycles_limit and self._responding[k]:
                        self._responding[k] = False
                        self._fault(f"not_responding:{name}", f"motor {self.ids[k]} missed {self._missed[k]} reads")
                        self.hold()
            except Exception as exc:  # the I/O boundary: pyserial's SerialException, OSError, SDK errors
                self._fault("port_lost", f"{self.config.port}: {type(exc).__name__}: {exc}")
        if "port_lost" in self.faults:
            stale = [f"stale:{n}" for n in self.joint_names]
        return JointState(time.time_ns(), self.robot.root_link, self.joint_names, self._position.copy(),
                          self._velocity.copy(), self._current.copy(), tuple(sorted(self.faults)) + tuple(stale))

    def command(self, targets: JointTargets) -> JointTargets:
        if self.port is None:
            raise RuntimeError("LEAP hand: command before connect()")
        if self.faults:
            raise CommandError("fault", f"LEAP hand is faulted ({', '.join(sorted(self.faults))}); holding")
        sent = self.guard.check(targets, time.monotonic())
        goal = self._last_targets.copy() if self._last_targets is not None else self._position.copy()
        goal[[self.joint_names.index(n) for n in sent.names]] = sent.position
        try:
            if not self._sync_write(dx.GOAL_POSITION, self.to_ticks(goal)):
                self._fault("port_lost", "sync write of goal positions failed")
        except Exception as exc:
            self._fault("port_lost", f"{self.config.port}: {type(exc).__name__}: {exc}")
        self._last_targets = goal
        return sent

    def hold(self) -> None:
        """Motors keep their goal positions (the hand keeps its grip); new commands are refused while faulted."""
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def reboot(self, joint: str) -> None:
        """Explicit recovery of one motor: reboot (clears its hardware error), restore mode, gains, torque."""
        k = self.joint_names.index(joint)
        motor_id = self.ids[k]
        self.packets.reboot(self.port, motor_id)
        time.sleep(0.05)
        self._responding[k] = True
        self._missed[k] = 0
        for name in [f for f in self.faults if f.endswith(f":{joint}")]:
            del self.faults[name]
        scale = self.config.side_gain_scale if joint in SIDE_JOINTS else 1.0
        self._write(motor_id, dx.OPERATING_MODE, dx.CURRENT_BASED_POSITION)
        self._write(motor_id, dx.POSITION_P_GAIN, round(self.config.p_gain * scale))
        self._write(motor_id, dx.POSITION_D_GAIN, round(self.config.d_gain * scale))
        self._write(motor_id, dx.GOAL_CURRENT, int(round(self.config.goal_current_ma / dx.CURRENT_UNIT_MA)))
        self._write(motor_id, dx.GOAL_POSITION, int(self.to_ticks(self._position)[k]))
        self._write(motor_id, dx.TORQUE_ENABLE, 1)

    def disable(self) -> None:
        if self.port is not None and "port_lost" not in self.faults:
            try:
                self._sync_write(dx.TORQUE_ENABLE, [0] * len(self.ids))
            except Exception as exc:
                self._fault("port_lost", f"torque off failed: {exc}")

    def close(self) -> None:
        if self.port is None:
            return
        self.disable()
        try:
            self.port.closePort()
        except Exception:
            pass
        self.port = None


def dx_sdk():
    import dynamixel_sdk

    return dynamixel_sdk
