"""The xArm7 driver against a stand-in for the SDK's XArmAPI that keeps the controller's state machine."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core.messages import JointTargets
from core.robots.config import load_robot_config
from core.robots.description import load_assembly
from core.safety import CommandError
from drivers.fake_xarm import FakeXArmAPI
from drivers.xarm7 import XArm7Driver, XArmDriverConfig


@pytest.fixture()
def arm():
    apis = []

    def factory(ip):
        apis.append(FakeXArmAPI(ip, is_radian=True, do_not_open=True))
        return apis[-1]

    driver = XArm7Driver(load_robot_config("xarm7", "arm"), XArmDriverConfig(ip="10.0.0.7"), factory,
                         assembly=load_assembly("leap", "xarm7"))
    driver.connect()
    yield driver, apis[0]
    driver.close()


def stream(driver, joint: str, to: float, seconds: float = 0.5, rate: float = 100.0):
    """A smooth (cosine) move of one joint from where it is, one command per period."""
    start = driver.read_state().position[driver.joint_names.index(joint)]
    steps = int(seconds * rate)
    for k in range(1, steps + 1):
        time.sleep(1.0 / rate)
        s = 0.5 - 0.5 * np.cos(np.pi * k / steps)
        driver.command(JointTargets(0, "base", (joint,), np.array([start + s * (to - start)])))


def test_connect_runs_the_documented_sequence_and_sets_controller_safety(arm):
    driver, api = arm
    assert api.calls[:6] == ["connect", "clean_warn", "clean_error", "motion_enable(True)", "set_mode(1)", "set_state(0)"]
    assert api.mode == 1 and api.state == 2 and api.enabled
    assert api.settings["collision_sensitivity"] == 3 and api.settings["reduced_mode"] and api.settings["fence_mode"]
    assert api.settings["tcp_boundary"] == [850.0, 150.0, 600.0, -600.0, 800.0, 5.0]
    joint_range = api.settings["joint_range"]
    assert len(joint_range) == 14 and joint_range[2] == pytest.approx(-2.059 + 0.02)  # joint2 lower, inside config
    assert driver.read_state().faults == ()


def test_streaming_moves_the_arm(arm):
    driver, api = arm
    stream(driver, "joint1", 0.3)
    time.sleep(0.02)  # the next real-time report carries the last command
    state = driver.read_state()
    assert state.position[0] == pytest.approx(0.3, abs=1e-6) and api.angles[0] == pytest.approx(0.3)
    assert not state.faults


def test_controller_error_stops_streaming_and_recover_restores(arm):
    driver, api = arm
    stream(driver, "joint1", 0.1, seconds=0.2)
    api.inject_error(31)  # a collision detected by the controller's current monitoring
    with pytest.raises(CommandError, match="C31 collision"):
        driver.command(JointTargets(0, "base", ("joint1",), np.array([0.1])))
    assert "C31 collision caused abnormal current" in driver.read_state().faults
    with pytest.raises(CommandError, match="faulted"):  # refused until recovered
        driver.command(JointTargets(0, "base", ("joint1",), np.array([0.1])))
    driver.recover()
    assert api.calls[-4:] == ["clean_error", "motion_enable(True)", "set_mode(1)", "set_state(0)"]
    assert driver.read_state().faults == ()
    stream(driver, "joint1", 0.0, seconds=0.2)
    assert api.angles[0] == pytest.approx(0.0)


def test_recover_does_not_trust_a_report_from_before_the_error_was_cleared(arm):
    driver, api = arm
    api.inject_error(31)
    time.sleep(0.02)  # a real-time report carries the error
    assert "C31 collision caused abnormal current" in driver.read_state().faults
    api.reports_held.set()  # the next report is late: the last one received still says C31
    driver.recover()
    assert driver.read_state().faults == ()
    api.reports_held.clear()


def test_an_estop_that_stays_pressed_does_not_recover(arm):
    driver, api = arm
    api.inject_error(1)
    assert "C1 emergency stop button pressed" in driver.read_state().faults
    with pytest.raises(ConnectionError, match="clean_error returned 1 .C1 emergency stop"):
        driver.recover()
    api.estop_pressed = False  # released on the hardware
    driver.recover()
    assert driver.read_state().faults == ()


def test_emergency_stop_and_disconnect_are_faults(arm):
    driver, api = arm
    driver.emergency_stop()
    assert api.calls[-1] == "emergency_stop" and not api.enabled
    assert "emergency_stop" in driver.read_state().faults
    api.disconnect()
    state = driver.read_state()
    assert "disconnected" in state.faults and "stale" in state.faults


def test_driver_side_limits_come_before_the_controller(arm):
    driver, api = arm
    with pytest.raises(CommandError, match="rad/s"):  # our guard refuses a jump: the controller never sees it
        driver.command(JointTargets(0, "base", ("joint1",), np.array([1.0])))
    with pytest.raises(CommandError, match="outside the workspace box"):
        stream(driver, "joint2", -1.9, seconds=3.0)  # folding back takes the palm out of the box
    assert driver.guard.rejections["velocity"] == 1 and driver.guard.rejections["workspace"] == 1
    assert api.error_code == 0


def test_probe_reads_without_writing():
    api = FakeXArmAPI("10.0.0.7", do_not_open=True)
    api.inject_error(22)
    report = XArm7Driver(load_robot_config("xarm7", "arm"), XArmDriverConfig(ip="10.0.0.7"), lambda ip: api).probe()
    assert report["error"] == "C22 self-collision" and report["joints"]["joint4"] == pytest.approx(0.9)
    assert api.calls == ["connect", "disconnect"] and api.error_code == 22  # nothing cleared, enabled or set


def test_online_trajectory_mode():
    api = FakeXArmAPI("10.0.0.7", do_not_open=True)
    driver = XArm7Driver(load_robot_config("xarm7", "arm"), XArmDriverConfig(ip="10.0.0.7", mode="online_trajectory"),
                         lambda ip: api)
    driver.connect()
    assert api.mode == 6 and "set_mode(6)" in api.calls
    stream(driver, "joint1", 0.2, seconds=0.3)
    assert api.angles[0] == pytest.approx(0.2) and api.settings["last_speed"] == pytest.approx(1.5)
    driver.close()


def test_state_comes_from_the_real_time_report(arm):
    driver, api = arm
    time.sleep(0.05)
    polls = api.polls
    for _ in range(10):
        state = driver.read_state()
        time.sleep(0.005)
    assert api.polls == polls  # no request per read: the 200 Hz report carried the joints
    assert state.position[3] == pytest.approx(0.9)
    api.inject_error(35)
    time.sleep(0.03)
    assert "C35 safety boundary limit" in driver.read_state().faults


def test_a_nan_command_never_reaches_the_controller(arm):
    driver, api = arm
    calls = len(api.calls)
    with pytest.raises(CommandError, match="non-finite"):
        driver.command(JointTargets(0, "base", ("joint1",), np.array([np.nan])))
    assert not any(c.startswith("set_servo") for c in api.calls[calls:])


def test_a_servo_error_stops_streaming_with_its_name(arm):
    """A servo fault (over-temperature among its causes) is the controller's C1x error: streaming stops."""
    driver, api = arm
    api.inject_error(14)
    time.sleep(0.02)
    assert any("C14 servo motor 4 error" in f for f in driver.read_state().faults)
    with pytest.raises(CommandError):
        driver.command(JointTargets(0, "base", ("joint1",), np.array([0.0])))
