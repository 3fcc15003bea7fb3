"""The Allegro Hand V4 over CAN (python-can: SocketCAN, PCAN, or the virtual
bus of the tests). The hand takes torques, not positions: a PD loop at
333 Hz in its own thread reads the 16 joint positions (one remote request per
finger), turns the joint targets into torques with the gains and torque
limits of the config, and sends them (one frame per finger).

Faults: a finger that does not answer within the loop's budget for
`missed_cycles_limit` cycles is `no_response` (torques go to zero, the hand
goes limp rather than push blind); the hand's status bits (joint or palm
overheat, throttling, joint communication) are read every
`status_every` cycles. No exception escapes `read_state` or `command`.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from core.driver_interfaces import JointDriver
from core.messages import JointState, JointTargets
from core.robots.config import RobotConfig
from core.robots.limits import JointLimits
from core.safety import CommandError, CommandGuard, SafetyConfig
from drivers import allegro_protocol as ap

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AllegroDriverConfig:
    interface: str = "socketcan"
    """python-can interface: socketcan, pcan, virtual, udp_multicast"""
    channel: str = "can0"
    bitrate: int = 1_000_000
    loop_hz: float = 333.0
    kp: float = 1.5
    """normalised torque per rad (1 = full scale)"""
    kd: float = 0.04
    """normalised torque per rad/s"""
    torque_limit: float = 0.6
    """of full scale; the fingers' motors overheat when held at full torque"""
    reply_timeout_s: float = 0.002
    missed_cycles_limit: int = 10
    status_every: int = 100
    safety: SafetyConfig = field(default_factory=SafetyConfig)


class AllegroHandDriver(JointDriver):
    def __init__(self, robot: RobotConfig, config: AllegroDriverConfig = AllegroDriverConfig()):
        if robot.kind != "hand":
            raise ValueError(f"{robot.name} is not a hand")
        if len(robot.joint_names) != 16:
            raise ValueError(f"the Allegro protocol has 16 joints, {robot.name} has {len(robot.joint_names)}")
        self.robot, self.config = robot, config
        self.joint_names = tuple(robot.joint_names)
        self.guard = CommandGuard(JointLimits.from_joints(robot.joints), config.safety)
        self.faults: dict[str, str] = {}
        self.bus = None
        self._lock = threading.Lock()
        self._position = np.zeros(16)
        self._velocity = np.zeros(16)
        self._torque = np.zeros(16)
        self._target: np.ndarray | None = None
        self._missed = np.zeros(4, dtype=int)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.cycles = 0
        self.cycle_seconds: list[float] = []

    def connect(self) -> None:
        import can

        kwargs = {"bitrate": self.config.bitrate} if self.config.interface in ("socketcan", "pcan") else {}
        self.bus = can.Bus(interface=self.config.interface, channel=self.config.channel, **kwargs)
        self._send(ap.SET_PERIOD, b"\x00" * 8)  # no broadcasts: the hand answers requests only
        info = self._request(ap.HAND_INFO, timeout=0.1)
        if info is None:
            self.bus.shutdown()
            raise ConnectionError(f"no Allegro hand answers on {self.config.interface}:{self.config.channel}")
        for finger in range(4):
            if not self._read_finger(finger, timeout=0.1):
                raise ConnectionError(f"Allegro finger {finger} does not report its joints")
        with self._lock:
            self._target = self._position.copy()  # hold where it is
        self._send_torques(np.zeros(16))
        self._send(ap.SYSTEM_ON)
        self.guard.reset(self.joint_names, self._position, time.monotonic())
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="allegro-pd", daemon=True)
        self._thread.start()

    def probe(self) -> dict:
        """Open the bus, read the hand's info and every finger's joints and temperatures without switching the
        motors on or sending a torque (`deploy drivers check`)."""
        import can

        kwargs = {"bitrate": self.config.bitrate} if self.config.interface in ("socketcan", "pcan") else {}
        self.bus = can.Bus(interface=self.config.interface, channel=self.config.channel, **kwargs)
        try:
            info = self._request(ap.HAND_INFO, timeout=0.1)
            if info is None:
                raise ConnectionError(f"no Allegro hand answers on {self.config.interface}:{self.config.channel}")
            report = {"bus": f"{self.config.interface}:{self.config.channel}", **ap.decode_info(info), "fingers": {}}
            for finger in range(4):
                answers = self._read_finger(finger, timeout=0.1)
                temperatures = self._request(ap.TEMPERATURE, finger, timeout=0.1)
                names = self.joint_names[4 * finger:4 * finger + 4]
                report["fingers"][finger] = dict(
                    answers=answers, joints=dict(zip(names, map(float, self._position[4 * finger:4 * finger + 4]))),
                    temperatures_c=list(temperatures[:4]) if temperatures is not None else None)
            return report
        finally:
            self.bus.shutdown()
            self.bus = None

    # --- bus ---
    def _send(self, command: int, data: bytes = b"", finger: int = 0, remote: bool = False) -> None:
        import can

        self.bus.send(can.Message(arbitration_id=ap.can_id(command, finger), data=data, is_remote_frame=remote,
                                  is_extended_id=False, dlc=0 if remote and not data else None))

    def _request(self, command: int, finger: int = 0, timeout: float | None = None) -> bytes | None:
        """A remote request and its answer (frames for other ids are skipped), or None on timeout."""
        self._send(command, finger=finger, remote=True)
        deadline = time.monotonic() + (timeout or self.config.reply_timeout_s)
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is not None and not msg.is_remote_frame and ap.command_of(msg.arbitration_id) == command + finger:
                return bytes(msg.data)
        return None

    def _read_finger(self, finger: int, timeout: float | None = None) -> bool:
        data = self._request(ap.FINGER_POSE, finger, timeout)
        if data is None:
            return False
        with self._lock:
            self._position[4 * finger:4 * finger + 4] = ap.decode_positions(data)
        return True

    def _send_torques(self, torque: np.ndarray) -> None:
        for finger in range(4):
            self._send(ap.SET_TORQUE, ap.encode_torques(list(torque[4 * finger:4 * finger + 4])), finger)

    # --- the PD loop ---
    def _loop(self) -> None:
        c = self.config
        period = 1.0 / c.loop_hz
        next_cycle = time.monotonic()
        previous = self._position.copy()
        while not self._stop.is_set():
            start = time.monotonic()
            try:
                for finger in range(4):
                    self._missed[finger] = 0 if self._read_finger(finger) else self._missed[finger] + 1
                    if self._missed[finger] >= c.missed_cycles_limit:
                        self._fault(f"no_response:finger{finger}", f"finger {finger} missed {self._missed[finger]} reads")
                with self._lock:
                    self._velocity = (self._position - previous) / period
                    previous = self._position.copy()
                    target = self._target
                    limp = bool(self.faults) or target is None
                torque = np.zeros(16) if limp else np.clip(
                    c.kp * (target - previous) - c.kd * self._velocity, -c.torque_limit, c.torque_limit)
                self._send_torques(torque)
                self._torque = torque
                self.cycles += 1
                if self.cycles % c.status_every == 0:
                    self._status()
            except Exception as exc:  # the I/O boundary: a bus error is a fault, and the loop goes on idling
                self._fault("bus_error", f"{type(exc).__name__}: {exc}")
            self.cycle_seconds.append(time.monotonic() - start)
            next_cycle += period
            time.sleep(max(0.0, next_cycle - time.monotonic()))
            if next_cycle < time.monotonic() - period:
                next_cycle = time.monotonic()  # overran: no burst of catch-up cycles

    def _status(self) -> None:
        data = self._request(ap.HAND_INFO)
        if data is not None:
            for name in ap.decode_info(data)["faults"]:
                self._fault(name, "reported by the hand's status")

    def _fault(self, name: str, detail: str) -> None:
        if name not in self.faults:
            log.error("Allegro fault %s: %s", name, detail)
            self.faults[name] = detail

    # --- JointDriver ---
    def read_state(self) -> JointState:
        with self._lock:
            position, velocity = self._position.copy(), self._velocity.copy()
        stale = tuple(f"stale:finger{f}" for f in range(4) if self._missed[f] > 0)
        return JointState(time.time_ns(), self.robot.root_link, self.joint_names, position, velocity,
                          self._torque.copy(), tuple(sorted(self.faults)) + stale)

    def command(self, targets: JointTargets) -> JointTargets:
        if self.bus is None:
            raise RuntimeError("Allegro: command before connect()")
        if self.faults:
            raise CommandError("fault", f"Allegro is faulted ({', '.join(sorted(self.faults))}); limp")
        sent = self.guard.check(targets, time.monotonic())
        with self._lock:
            target = self._target.copy()
            target[[self.joint_names.index(n) for n in sent.names]] = sent.position
            self._target = target
        return sent

    def hold(self) -> None:
        """The PD loop keeps the last targets (the grip stays)."""
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def disable(self) -> None:
        with self._lock:
            self._target = None  # the loop sends zero torque
        if self.bus is not None:
            try:
                self._send_torques(np.zeros(16))
                self._send(ap.SYSTEM_OFF)
            except Exception as exc:
                self._fault("bus_error", f"system off failed: {exc}")

    def close(self) -> None:
        if self.bus is None:
            return
        self.disable()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        self.bus.shutdown()
        self.bus = None
