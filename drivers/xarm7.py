"""The uFactory xArm7 through `xarm-python-sdk`.

Connect: version, clear warnings and errors, enable motion, write the
controller-side safety (collision sensitivity, reduced TCP boundary and joint
ranges from config, reduced and fence mode on: defence in depth with our own
limits), then mode (1: servo, streamed `set_servo_angle_j` in radians; or 6:
the controller's online trajectory planning, `set_servo_angle`) and state 0.
A controller error (C22 self-collision, C23 joint limit, C24 speed, C31
collision current, C35 safety boundary, ...) becomes a named fault:
streaming stops (commands are refused), the arm holds, and `recover()` runs
clear -> enable -> mode -> state again (`deploy robot recover` asks first).
Joint state comes from the controller's 200 Hz real-time report (polled only
when no report is fresh). No exception escapes `read_state` or `command`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from core.driver_interfaces import JointDriver
from core.messages import JointState, JointTargets
from core.robots.config import RobotConfig
from core.robots.limits import JointLimits
from core.safety import CommandError, CommandGuard, SafetyConfig, palm_workspace_check
from drivers import xarm_codes as xc

log = logging.getLogger(__name__)


class SDKLog(logging.Handler):
    """The xArm SDK's own log taken off the console while it is in use: the SDK prints every failed call to
    stdout (about 45 lines for one unreachable arm). Its records go to this module's logger at DEBUG and are
    counted; `summary()` is the one line worth showing."""

    def __init__(self):
        super().__init__()
        self.records: list[logging.LogRecord] = []
        self._saved: list[logging.Handler] | None = None

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)
        log.debug("xArm SDK: %s", record.getMessage())

    def summary(self) -> str:
        errors = [r for r in self.records if r.levelno >= logging.ERROR]
        if not self.records:
            return ""
        last = errors[-1] if errors else self.records[-1]
        return f"the xArm SDK logged {len(self.records)} line(s), {len(errors)} error(s) (last: {last.getMessage()})"

    def __enter__(self) -> SDKLog:
        try:
            from xarm.core.utils.log import logger
        except ImportError:  # a test's fake API has no SDK logger
            return self
        self._logger, self._saved = logger, list(logger.handlers)
        logger.handlers = [self]
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is not None:
            self._logger.handlers = self._saved


@dataclass(frozen=True)
class XArmDriverConfig:
    ip: str = "192.168.1.208"
    mode: Literal["servo", "online_trajectory"] = "servo"
    """servo (mode 1): targets streamed at the control rate and followed at once; online_trajectory (mode 6):
    each target re-plans the controller's own trajectory within the config's speed and acceleration."""
    collision_sensitivity: int = 3
    """0 (off) .. 5 (most sensitive)."""
    tcp_boundary_mm: tuple[float, float, float, float, float, float] = (850.0, 150.0, 600.0, -600.0, 800.0, 5.0)
    """Controller-side TCP fence: x max, x min, y max, y min, z max, z min (base frame, mm)."""
    joint_range_margin: float = 0.02
    """rad inside the config limits for the controller's reduced joint ranges."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)


def _sdk_api(ip: str):
    from xarm.wrapper import XArmAPI

    return XArmAPI(ip, is_radian=True, do_not_open=True)


class XArm7Driver(JointDriver):
    def __init__(self, robot: RobotConfig, config: XArmDriverConfig = XArmDriverConfig(),
                 api_factory: Callable[[str], object] = _sdk_api, assembly=None):
        if robot.kind != "arm":
            raise ValueError(f"{robot.name} is not an arm")
        self.robot, self.config, self.api_factory = robot, config, api_factory
        self.joint_names = tuple(robot.joint_names)
        self.limits = JointLimits.from_joints(robot.joints)
        self.guard = CommandGuard(self.limits, config.safety)
        if assembly is not None:  # with the hand's geometry: the palm must stay inside the workspace box
            self.guard.workspace = palm_workspace_check(assembly, config.safety.workspace)
        self.faults: dict[str, str] = {}
        self.api = None
        self._mode = xc.SERVO_MODE if config.mode == "servo" else xc.ONLINE_TRAJECTORY_MODE
        self._position = np.asarray(robot.home_vector(), dtype=float)
        self._velocity = np.zeros(len(self.joint_names))
        self._effort = np.zeros(len(self.joint_names))
        self._report: tuple | None = None
        """(time, joints, velocities, error code) of the last real-time report"""

    def _check(self, step: str, code: int) -> None:
        if code != 0:
            raise ConnectionError(f"xArm at {self.config.ip}: {step} returned {code}"
                                  + (f" ({xc.error_name(self.api.error_code)})" if self.api.error_code else ""))

    def connect(self) -> None:
        self.api = self.api_factory(self.config.ip)
        with SDKLog() as sdk:
            self.api.connect()
        if not self.api.connected:
            raise ConnectionError(f"no xArm answers at {self.config.ip}" + (f"; {sdk.summary()}" if sdk.records else ""))
        code, version = self.api.get_version()
        log.info("xArm %s firmware %s", self.config.ip, version)
        self.api.register_report_callback(self._on_report, report_cartesian=False, report_joints=True,
                                          report_state=True, report_error_code=True, report_warn_code=True,
                                          report_mtable=False, report_mtbrake=False, report_cmd_num=False)
        self._start_sequence()
        self._apply_safety()
        self.read_state()
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def probe(self) -> dict:
        """Connect and read the controller's state without changing anything (`deploy drivers check`)."""
        api = self.api_factory(self.config.ip)
        with SDKLog() as sdk:
            api.connect()
            if not api.connected:
                raise ConnectionError(f"no xArm answers at {self.config.ip}" + (f"; {sdk.summary()}" if sdk.records else ""))
            code, version = api.get_version()
            if code != 0:
                api.disconnect()
                raise ConnectionError(f"{self.config.ip} does not answer as an xArm controller (get_version: code "
                                      f"{code}); {sdk.summary()}")
            code, (position, _, _) = api.get_joint_states(is_radian=True)
        try:
            return {"ip": self.config.ip, "version": version, "mode": api.mode, "state": api.state,
                    "error": xc.error_name(api.error_code) if api.error_code else "",
                    "warning": xc.warning_name(api.warn_code) if api.warn_code else "",
                    "joints": dict(zip(self.joint_names, map(float, position[:7])))}
        finally:
            api.disconnect()

    def _start_sequence(self) -> None:
        """The documented bring-up: clear warnings and errors, enable, servo mode, state 0."""
        self.api.clean_warn()
        self._check("clean_error", self.api.clean_error())
        if self.api.error_code:
            raise ConnectionError(f"xArm error that does not clear: {xc.error_name(self.api.error_code)}")
        self._check("motion_enable", self.api.motion_enable(enable=True))
        self._check("set_mode", self.api.set_mode(self._mode))
        self._check("set_state", self.api.set_state(0))

    def _apply_safety(self) -> None:
        c, m = self.config, self.config.joint_range_margin
        joint_range = [v for lo, hi in zip(self.limits.lower, self.limits.upper) for v in (lo + m, hi - m)]
        self._check("set_collision_sensitivity", self.api.set_collision_sensitivity(c.collision_sensitivity))
        self._check("set_reduced_tcp_boundary", self.api.set_reduced_tcp_boundary(list(c.tcp_boundary_mm)))
        self._check("set_reduced_joint_range", self.api.set_reduced_joint_range(joint_range, is_radian=True))
        self._check("set_reduced_max_joint_speed",
                    self.api.set_reduced_max_joint_speed(float(self.limits.velocity.max()), is_radian=True))
        self._check("set_reduced_mode", self.api.set_reduced_mode(True))
        self._check("set_fence_mode", self.api.set_fence_mode(True))

    def _fault(self, name: str, detail: str) -> None:
        if name not in self.faults:
            log.error("xArm fault %s: %s", name, detail)
            self.faults[name] = detail

    def _note_controller(self) -> None:
        if not self.api.connected:
            self._fault("disconnected", f"lost the connection to {self.config.ip}")
        elif self.api.error_code:
            self._fault(xc.error_name(self.api.error_code), f"controller error {self.api.error_code}")

    def _on_report(self, data: dict) -> None:
        """The controller's 200 Hz real-time report (the SDK's report thread)."""
        now = time.monotonic()
        joints = np.asarray(data.get("joints", [])[:7], dtype=float)
        if len(joints) == 7:
            previous = self._report
            velocity = (joints - previous[1]) / (now - previous[0]) if previous and now > previous[0] else np.zeros(7)
            self._report = (now, joints, velocity, int(data.get("error_code", 0)))

    def read_state(self) -> JointState:
        report = self._report
        if self.api is not None and report is not None and time.monotonic() - report[0] < 0.05:
            _, self._position, self._velocity, error = report  # fresh from the real-time report: no request
            if error:
                self._fault(xc.error_name(error), f"controller error {error}")
            self._note_controller()
        elif self.api is not None:
            try:
                code, (position, velocity, effort) = self.api.get_joint_states(is_radian=True)
                if code == 0:
                    self._position = np.asarray(position[:7], dtype=float)
                    self._velocity = np.asarray(velocity[:7], dtype=float)
                    self._effort = np.asarray(effort[:7], dtype=float)
                self._note_controller()
            except Exception as exc:  # the SDK's socket errors: a fault, never an exception out of the driver
                self._fault("disconnected", f"{type(exc).__name__}: {exc}")
        stale = ("stale",) if "disconnected" in self.faults else ()
        return JointState(time.time_ns(), self.robot.root_link, self.joint_names, self._position.copy(),
                          self._velocity.copy(), self._effort.copy(), tuple(sorted(self.faults)) + stale)

    def command(self, targets: JointTargets) -> JointTargets:
        if self.api is None:
            raise RuntimeError("xArm: command before connect()")
        if self.faults:
            raise CommandError("fault", f"xArm is faulted ({', '.join(sorted(self.faults))}); holding")
        sent = self.guard.check(targets, time.monotonic())
        goal = self._position.copy()
        goal[[self.joint_names.index(n) for n in sent.names]] = sent.position
        try:
            if self._mode == xc.SERVO_MODE:
                code = self.api.set_servo_angle_j(goal.tolist(), is_radian=True)
            else:
                code = self.api.set_servo_angle(angle=goal.tolist(), speed=float(self.limits.velocity.min()),
                                                mvacc=float(self.limits.acceleration.min()), is_radian=True, wait=False)
        except Exception as exc:
            self._fault("disconnected", f"{type(exc).__name__}: {exc}")
            raise CommandError("fault", f"xArm: {exc}") from None
        if code != 0:
            self._note_controller()
            if not self.faults:
                self._fault(f"command_refused:{code}", f"set_servo_angle_j returned {code} "
                                                       f"(mode {self.api.mode}, state {self.api.state})")
            self.hold()
            raise CommandError("fault", f"xArm refused the command: {', '.join(sorted(self.faults))}")
        self._position = goal
        return sent

    def hold(self) -> None:
        """Stop streaming: in servo mode the arm stays at its last target."""
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def emergency_stop(self) -> None:
        """The e-stop path (a key, a topic, SIGINT): stop now, motors off."""
        self._fault("emergency_stop", "stopped by request")
        if self.api is not None:
            try:
                self.api.emergency_stop()
            except Exception as exc:
                self._fault("disconnected", f"emergency stop could not be sent: {exc}")

    def recover(self) -> None:
        """clear -> enable -> mode -> state, after a fault; raises if the controller keeps its error."""
        self._start_sequence()
        self.faults.clear()
        self._report = None  # a report from before clean_error may still carry the cleared error: ask the controller
        self.read_state()
        if self.faults:
            raise ConnectionError(f"xArm did not recover: {', '.join(sorted(self.faults))}")
        self.guard.reset(self.joint_names, self._position, time.monotonic())

    def disable(self) -> None:
        if self.api is not None and self.api.connected:
            try:
                self.api.motion_enable(enable=False)
            except Exception as exc:
                self._fault("disconnected", f"motion disable failed: {exc}")

    def close(self) -> None:
        if self.api is None:
            return
        self.disable()
        try:
            self.api.disconnect()
        except Exception:
            pass
        self.api = None
