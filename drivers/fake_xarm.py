"""A stand-in for the xArm SDK's `XArmAPI` that keeps the controller's state
machine: connection, error and warning codes (cleared only when their cause
is gone), motion enable, mode and state, return codes, and joints that follow
servo commands. The driver is tested against it exactly as it calls the SDK.

    api = FakeXArmAPI("192.168.1.208", is_radian=True, do_not_open=True)
    api.inject_error(31)     # a collision: state 4, motion stops, error 31
"""

from __future__ import annotations

import math
import threading
import time

from drivers import xarm_codes as xc

LIMIT = math.radians(360.0)
MAX_SPEED = math.radians(180.0)  # rad/s, the controller's joint speed limit


class FakeXArmAPI:
    def __init__(self, port=None, is_radian=True, do_not_open=False, **kwargs):
        self.ip, self.is_radian = port, is_radian
        self.connected = False
        self.version = "v2.4.0-fake"
        self.error_code, self.warn_code = 0, 0
        self.mode, self.state = 0, xc.STOPPED
        self.enabled = False
        self.angles = [0.0, -0.2, 0.0, 0.9, 0.0, 1.1, 0.0]
        self.velocities = [0.0] * 7
        self.settings: dict[str, object] = {}
        self.calls: list[str] = []
        self._last_servo = None
        self.estop_pressed = False
        self._report_callbacks: list = []
        self.polls = 0
        self._reporter: threading.Thread | None = None
        self.reports_held = threading.Event()
        """Set: the report socket delivers nothing (a late or congested report stream)."""
        if not do_not_open:
            self.connect()

    # --- connection ---
    def connect(self, port=None, **kwargs):
        self.calls.append("connect")
        self.connected = True

    def disconnect(self):
        self.calls.append("disconnect")
        self.connected = False
        if self._reporter is not None:
            self._reporter.join(1.0)
            self._reporter = None

    def register_report_callback(self, callback=None, report_cartesian=True, report_joints=True, report_state=True,
                                 report_error_code=True, report_warn_code=True, report_mtable=True,
                                 report_mtbrake=True, report_cmd_num=True):
        """The controller's real-time report: 200 Hz while connected, as the report socket pushes it."""
        self._report_callbacks.append(callback)
        if self._reporter is None:
            self._reporter = threading.Thread(target=self._report, daemon=True)
            self._reporter.start()
        return 0

    def _report(self) -> None:
        while self.connected:
            data = {"joints": list(self.angles), "error_code": self.error_code, "warn_code": self.warn_code,
                    "state": self.state}
            for callback in [] if self.reports_held.is_set() else list(self._report_callbacks):
                callback(data)
            time.sleep(0.005)

    def get_version(self):
        return (0, self.version) if self.connected else (xc.NOT_CONNECTED, "")

    # --- errors ---
    def inject_error(self, code: int) -> None:
        """The controller raises `code`: motion stops, the state goes to 4 (C1: the e-stop button, held)."""
        self.error_code, self.state = code, xc.STOPPED
        if code == 1:
            self.estop_pressed, self.enabled = True, False

    def clean_error(self):
        self.calls.append("clean_error")
        if not self.connected:
            return xc.NOT_CONNECTED
        if self.error_code == 1 and self.estop_pressed:
            return xc.HAS_ERROR  # an e-stop error stays until the button is released
        self.error_code = 0
        return 0

    def clean_warn(self):
        self.calls.append("clean_warn")
        self.warn_code = 0
        return 0

    def get_err_warn_code(self, show=False, lang="en"):
        return 0, [self.error_code, self.warn_code]

    # --- state machine ---
    def motion_enable(self, enable=True, servo_id=None):
        self.calls.append(f"motion_enable({enable})")
        if not self.connected:
            return xc.NOT_CONNECTED
        self.enabled = bool(enable)
        if not enable:
            self.state = xc.STOPPED
        return 0

    def set_mode(self, mode=0, detection_param=0):
        self.calls.append(f"set_mode({mode})")
        if not self.connected:
            return xc.NOT_CONNECTED
        self.mode = mode
        return 0

    def set_state(self, state=0):
        self.calls.append(f"set_state({state})")
        if not self.connected:
            return xc.NOT_CONNECTED
        if state == 0:
            if self.error_code or not self.enabled:
                return xc.HAS_ERROR if self.error_code else xc.NOT_READY
            self.state = xc.SLEEPING
        elif state == 3:
            self.state = xc.SUSPENDED
        elif state == 4:
            self.state = xc.STOPPED
        return 0

    def emergency_stop(self):
        self.calls.append("emergency_stop")
        self.state, self.enabled = xc.STOPPED, False
        return 0

    # --- safety settings ---
    def set_collision_sensitivity(self, value, wait=True):
        self.settings["collision_sensitivity"] = value
        return 0

    def set_reduced_tcp_boundary(self, boundary):
        self.settings["tcp_boundary"] = list(boundary)
        return 0

    def set_reduced_joint_range(self, joint_range, is_radian=None):
        self.settings["joint_range"] = list(joint_range)
        return 0

    def set_reduced_max_joint_speed(self, speed, is_radian=None):
        self.settings["max_joint_speed"] = speed
        return 0

    def set_reduced_mode(self, on):
        self.settings["reduced_mode"] = bool(on)
        return 0

    def set_fence_mode(self, on):
        self.settings["fence_mode"] = bool(on)
        return 0

    # --- motion ---
    def _refuse_motion(self, mode: int) -> int:
        """The controller's answer to a motion command in `mode`: 0 to accept, else its return code."""
        if not self.connected:
            return xc.NOT_CONNECTED
        if self.error_code:
            return xc.HAS_ERROR
        if self.mode != mode or self.state not in xc.READY_STATES:
            return xc.STATE_NOT_READY
        return 0

    def set_servo_angle_j(self, angles, speed=None, mvacc=None, mvtime=None, is_radian=None, **kwargs):
        if refused := self._refuse_motion(xc.SERVO_MODE):
            return refused
        angles = [float(a) for a in angles][:7]
        rng = self.settings.get("joint_range") if self.settings.get("reduced_mode") else None
        for i, a in enumerate(angles):
            low, high = (rng[2 * i], rng[2 * i + 1]) if rng else (-LIMIT, LIMIT)
            if not low <= a <= high:
                self.inject_error(38 if rng else 23)
                return xc.HAS_ERROR
        now = time.monotonic()
        if self._last_servo is not None:
            dt = max(now - self._last_servo, 1e-3)
            if max(abs(a - b) for a, b in zip(angles, self.angles)) / dt > MAX_SPEED * 3:
                self.inject_error(24)
                return xc.HAS_ERROR
            self.velocities = [(a - b) / dt for a, b in zip(angles, self.angles)]
        self._last_servo = now
        self.angles = angles  # servo mode: the next controller cycle takes the command
        self.state = xc.IN_MOTION
        return 0

    def set_servo_angle(self, servo_id=None, angle=None, speed=None, mvacc=None, mvtime=None, relative=False,
                        is_radian=None, wait=False, timeout=None, radius=None, **kwargs):
        """Mode 6 (online trajectory): the target is re-planned at once; here the joints jump there, speed-capped."""
        if refused := self._refuse_motion(xc.ONLINE_TRAJECTORY_MODE):
            return refused
        self.settings["last_speed"], self.settings["last_mvacc"] = speed, mvacc
        self.angles = [float(a) for a in angle][:7]
        self.state = xc.IN_MOTION
        return 0

    def get_joint_states(self, is_radian=None, num=3):
        self.polls += 1
        if not self.connected:
            return xc.NOT_CONNECTED, [[0.0] * 7, [0.0] * 7, [0.0] * 7]
        effort = [0.5 * v for v in self.velocities]
        return 0, [list(self.angles), list(self.velocities), effort]
