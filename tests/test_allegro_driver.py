"""The Allegro driver's CAN protocol and PD loop against a fake hand on python-can's virtual bus."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core.messages import JointTargets
from core.robots.config import load_robot_config
from core.safety import CommandError
from drivers import allegro_protocol as ap
from drivers.allegro_hand import AllegroDriverConfig, AllegroHandDriver
from drivers.fake_allegro import FakeAllegro
from tests.helpers import wait_for


@pytest.fixture()
def hand(request):
    channel = f"allegro-{request.node.name}"
    robot = load_robot_config("allegro", "hand")
    fake = FakeAllegro(channel=channel, positions=robot.home_vector()).start()
    driver = AllegroHandDriver(robot, AllegroDriverConfig(interface="virtual", channel=channel))
    driver.connect()
    yield driver, fake
    driver.close()
    fake.stop()


def test_protocol_encoding():
    assert ap.can_id(ap.FINGER_POSE, 3) == 0x08C and ap.can_id(ap.SET_TORQUE, 0) == 0x180
    assert ap.decode_torques(ap.encode_torques([1.0, -0.5, 0.0, 2.0])) == [1.0, -0.5, 0.0, 1.0]  # clipped
    q = [0.1, -0.2, 1.0, 1.5]
    assert np.allclose(ap.decode_positions(ap.encode_positions(q)), q, atol=ap.POSITION_UNIT)
    info = ap.decode_info(ap.encode_info(0x400, 0x402, False, 30, ap.STATUS_MOTOR_ON | ap.STATUS_JOINT_TEMP_FAULT))
    assert info["motor_on"] and info["faults"] == ["joint_overheat"]


def test_pd_loop_reaches_targets(hand):
    driver, fake = hand
    assert wait_for(lambda: fake.motor_on, 2.0)  # the fake reads the bus on its own thread
    names = driver.joint_names
    home = np.asarray(driver.robot.home_vector())
    target = home.copy()
    target[[1, 5, 9, 13]] += 0.4
    for k in range(1, 81):  # streamed at 100 Hz
        time.sleep(0.01)
        driver.command(JointTargets(0, "base", names, home + (target - home) * min(1.0, k / 60)))
    time.sleep(0.5)
    state = driver.read_state()
    assert np.abs(state.position - target).max() < 0.02, state.position
    assert not state.faults, state.faults
    assert driver.cycles > 100, driver.cycles
    assert np.abs(state.effort).max() <= driver.config.torque_limit + 1e-9


def test_silent_hand_goes_limp_with_a_fault(hand):
    driver, fake = hand
    fake.inject("silent")
    time.sleep(0.2)
    state = driver.read_state()
    assert any(f.startswith("no_response:finger") for f in state.faults)
    with pytest.raises(CommandError, match="faulted"):
        driver.command(JointTargets(0, "base", ("joint_1.0",), np.array([0.1])))


def test_overheat_status_is_a_fault(hand):
    driver, fake = hand
    fake.inject("overheat")
    time.sleep(100 / driver.config.loop_hz + 0.5)
    assert "joint_overheat" in driver.read_state().faults


def test_disable_turns_the_motors_off(hand):
    driver, fake = hand
    driver.disable()
    time.sleep(0.05)
    assert not fake.motor_on and fake.torques == [0.0] * 16


def test_no_hand_no_connect():
    driver = AllegroHandDriver(load_robot_config("allegro", "hand"),
                               AllegroDriverConfig(interface="virtual", channel="nobody-here"))
    with pytest.raises(ConnectionError, match="no Allegro hand answers"):
        driver.connect()


def test_drivers_check_reads_the_hand_and_switches_nothing_on(capsys, request):
    from deploy.cli import main as deploy

    channel = f"allegro-{request.node.name}"
    robot = load_robot_config("allegro", "hand")
    positions = list(np.linspace(0.0, 0.5, 16))
    with FakeAllegro(channel=channel, positions=positions) as fake:
        fake.status_faults = ap.STATUS_TEMP_THROTTLE
        code = deploy(["drivers", "check", "--hand", "allegro", "--interface", "virtual", "--channel", channel])
        assert not fake.motor_on and fake.torque_frames == 0
    out = capsys.readouterr().out
    assert code == 1 and "temperature_throttle" in out  # a fault reported by the hand fails the check
    assert f"{robot.joint_names[15]} +0.500" in out and out.count("answers") == 4
    assert deploy(["drivers", "check", "--hand", "allegro", "--interface", "virtual", "--channel", "nobody-here"]) == 2


def test_nan_and_out_of_limit_commands_are_refused(hand):
    driver, fake = hand
    with pytest.raises(CommandError, match="non-finite"):
        driver.command(JointTargets(0, "base", ("joint_1.0",), np.array([np.nan])))
    with pytest.raises(CommandError):
        driver.command(JointTargets(0, "base", ("joint_1.0",), np.array([10.0])))  # far past its limit
    assert set(driver.guard.rejections) >= {"non_finite"}


def test_a_hand_that_drops_off_the_bus_goes_limp_with_a_fault(hand):
    driver, fake = hand
    fake.stop()  # unplugged: nothing answers any more
    time.sleep(0.3)
    assert any(f.startswith("no_response") for f in driver.read_state().faults)
