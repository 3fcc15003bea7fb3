"""The LEAP hand driver through dynamixel-sdk against a fake Protocol 2.0 bus on a pseudo-terminal."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from core.messages import JointTargets
from core.robots.config import load_robot_config
from core.safety import CommandError, SafetyConfig
from drivers import dynamixel_protocol as dx
from drivers.fake_dynamixel import FakeDynamixelBus
from drivers.leap_hand import LeapDriverConfig, LeapHandDriver, latency_timer_ms
from tests.helpers import Collector


@pytest.fixture()
def hand():
    with FakeDynamixelBus() as bus:
        driver = LeapHandDriver(load_robot_config("leap", "hand"), LeapDriverConfig(port=bus.port))
        driver.connect()
        yield driver, bus
        driver.close()


def settle(driver, cycles=40):
    for _ in range(cycles):
        state = driver.read_state()
        time.sleep(0.003)
    return state


def test_protocol_framing():
    assert dx.crc16(b"\xff\xff\xfd\x00\x01\x03\x00\x01") == 0x4E19  # the PING example of the Protocol 2.0 manual
    body = b"\x03\xff\xff\xfd\x10"
    assert dx.unstuff(dx.stuff(body)) == body and dx.stuff(body) == b"\x03\xff\xff\xfd\xfd\x10"
    parser = dx.Parser()
    wire = dx.packet(7, dx.WRITE, b"\x74\x00\xff\xff\xfd\x00")
    assert parser.feed(wire[:5]) == [] and parser.feed(wire[5:]) == [(7, dx.WRITE, b"\x74\x00\xff\xff\xfd\x00")]
    bad = bytearray(wire)
    bad[-1] ^= 1
    assert parser.feed(bytes(bad)) == ["crc_error"]


def test_connect_configures_current_based_position_control(hand):
    driver, _ = hand
    read1 = lambda motor, field: driver.packets.read1ByteTxRx(driver.port, motor, field[0])[0]  # noqa: E731
    read2 = lambda motor, field: driver.packets.read2ByteTxRx(driver.port, motor, field[0])[0]  # noqa: E731
    for motor in range(16):
        assert read1(motor, dx.OPERATING_MODE) == dx.CURRENT_BASED_POSITION
        assert read1(motor, dx.TORQUE_ENABLE) == 1
        assert read2(motor, dx.GOAL_CURRENT) == 350
    assert read2(0, dx.POSITION_P_GAIN) == 450 and read2(1, dx.POSITION_P_GAIN) == 600  # side joints x 0.75
    assert read2(4, dx.POSITION_D_GAIN) == 150 and read2(5, dx.POSITION_D_GAIN) == 200
    assert latency_timer_ms(driver.config.port) is None  # a pty has no FTDI latency timer


def test_joint_mapping(hand):
    driver, bus = hand
    assert driver.to_ticks(np.zeros(16)).tolist() == [2048] * 16  # flat hand = 180 deg on every motor
    assert np.allclose(driver.from_ticks(driver.to_ticks(np.full(16, 0.3))), 0.3, atol=2e-3)
    bus.inject("goal", (3, 3072))  # motor 3 turned 90 deg past flat
    state = settle(driver, 5)
    assert state.position[state.names.index("3")] == pytest.approx(math.pi / 2, abs=2e-3)


def test_commands_move_the_motors(hand):
    driver, _ = hand
    for k in range(1, 101):  # joint "1" to 0.5 rad at 2.5 rad/s, a command per cycle
        driver.command(JointTargets(0, "base", ("1", "5"), np.array([0.5, 0.3]) * min(1.0, k / 60)))
        state = driver.read_state()
        time.sleep(0.002)
    state = settle(driver)
    assert state.position[1] == pytest.approx(0.5, abs=2e-3) and state.position[5] == pytest.approx(0.3, abs=2e-3)
    assert not state.faults
    with pytest.raises(CommandError, match="rad/s"):
        driver.command(JointTargets(0, "base", ("1",), np.array([-0.3])))  # a 0.8 rad jump
    assert driver.guard.rejections == {"velocity": 1}


def test_corrupted_reply_is_retried_not_served_stale(hand):
    driver, bus = hand
    bus.inject("crc")
    state = driver.read_state()
    assert not state.faults  # the motor whose reply was corrupt was re-read on its own
    assert not driver.faults


def test_silent_motor_is_flagged_then_faulted(hand):
    driver, bus = hand
    bus.inject("silent", 5)
    time.sleep(0.05)
    first = driver.read_state()
    assert "stale:5" in first.faults and "not_responding:5" not in first.faults
    state = settle(driver, 4)
    assert "not_responding:5" in state.faults and "stale:5" in state.faults
    assert "stale:4" not in state.faults  # the other motors are still read
    with pytest.raises(CommandError, match="faulted"):
        driver.command(JointTargets(0, "base", ("1",), np.array([0.01])))


def test_overload_is_reported_and_reboot_restores(hand):
    driver, bus = hand
    bus.inject("overload", 9)
    time.sleep(0.05)
    state = settle(driver, driver.config.hardware_error_every + 1)
    assert "overload:9" in state.faults
    driver.reboot("9")
    assert "overload:9" not in driver.faults
    assert driver.packets.read1ByteTxRx(driver.port, 9, dx.TORQUE_ENABLE[0])[0] == 1
    assert driver.packets.read1ByteTxRx(driver.port, 9, dx.HARDWARE_ERROR[0])[0] == 0


def test_disconnect_mid_stream_is_a_fault_not_an_exception(hand):
    driver, bus = hand
    for _ in range(5):
        driver.read_state()
    bus.inject("disconnect")
    time.sleep(0.1)
    state = driver.read_state()
    assert "port_lost" in state.faults and all(f"stale:{n}" in state.faults for n in state.names)
    with pytest.raises(CommandError, match="port_lost"):
        driver.command(JointTargets(0, "base", ("1",), np.array([0.0])))
    driver.close()  # no exception either


def test_drivers_check_cli_moves_nothing(capsys):
    from deploy.cli import main as deploy

    with FakeDynamixelBus() as bus:
        assert deploy(["drivers", "check", "--hand", "leap", "--port", bus.port]) == 0
        out = capsys.readouterr().out
        assert "16/16 motors answer" in out and "torque off" in out
    assert deploy(["drivers", "check", "--hand", "leap", "--port", "/dev/does-not-exist"]) == 2


def test_hand_node_publishes_reports_and_safe_stops():
    from drivers.nodes import LeapHandNode, LeapNodeParams

    with FakeDynamixelBus() as bus:
        io = Collector()
        node = LeapHandNode(LeapNodeParams(driver=LeapDriverConfig(port=bus.port)), io)
        node.start()
        node.tick(time.time_ns())
        assert io.out[-1][0] == "state" and io.out[-1][1].names == node.driver.joint_names
        node.on_message("targets", JointTargets(0, "base", ("1",), np.array([2.0])))  # a jump: refused, reported
        assert io.events[-1][1] == "command_rejected:velocity"
        bus.inject("overload", 3)
        time.sleep(0.05)
        for _ in range(node.driver.config.hardware_error_every):
            node.tick(time.time_ns())
        assert ("fault" in [e[1] for e in io.events]) and any("overload:3" in e[2] for e in io.events)
        node.on_safe_stop("test")
        torque = [node.driver.packets.read1ByteTxRx(node.driver.port, m, dx.TORQUE_ENABLE[0])[0] for m in range(16)]
        assert torque == [0] * 16  # held, then disabled
        node.close()


def test_a_nan_command_is_refused_and_moves_nothing(hand):
    driver, _ = hand
    before = settle(driver, 5).position.copy()
    with pytest.raises(CommandError, match="non-finite"):
        driver.command(JointTargets(0, "base", ("1", "5"), np.array([np.nan, 0.1])))
    assert driver.guard.rejections == {"non_finite": 1}
    goal = driver.packets.read4ByteTxRx(driver.port, 1, dx.GOAL_POSITION[0])[0]
    assert np.allclose(settle(driver, 10).position, before, atol=2e-3)
    assert driver.packets.read4ByteTxRx(driver.port, 1, dx.GOAL_POSITION[0])[0] == goal


def test_an_overheating_motor_is_a_named_fault_and_commands_stop(hand):
    """The motor's temperature limit latches the overheating bit and switches its torque off: the driver names
    the fault and the joint, and refuses commands until a reboot."""
    driver, bus = hand
    bus.inject("overheating", 12)
    time.sleep(0.05)
    state = settle(driver, driver.config.hardware_error_every + 1)
    assert "overheating:12" in state.faults
    with pytest.raises(CommandError, match="faulted"):
        driver.command(JointTargets(0, "base", ("12",), np.array([0.0])))
    assert driver.packets.read1ByteTxRx(driver.port, 12, dx.TORQUE_ENABLE[0])[0] == 0


def test_the_hand_node_holds_when_targets_stop():
    """Targets flowed, then stopped for longer than the watchdog: the node holds the hand where it is (the goal
    written back to the motors' present position) and says so once."""
    from drivers.nodes import LeapHandNode, LeapNodeParams

    with FakeDynamixelBus() as bus:
        io = Collector()
        # a watchdog looser than the shipped 0.2 s: on a loaded machine one cycle of this loop can take longer
        safety = SafetyConfig(watchdog_s=1.0)
        node = LeapHandNode(LeapNodeParams(driver=LeapDriverConfig(port=bus.port, safety=safety)), io)
        node.start()
        start = node.driver.read_state().position.copy()
        for k in range(1, 31):  # joint "1" moving towards 0.3 rad, a command per cycle
            node.on_message("targets", JointTargets(0, "base", ("1",), np.array([start[1] + 0.01 * k])))
            node.tick(time.time_ns())
            time.sleep(0.005)
        assert not [e for e in io.events if e[1] == "watchdog"]
        time.sleep(node.driver.guard.config.watchdog_s + 0.1)
        for _ in range(3):
            node.tick(time.time_ns())
        assert [e[1] for e in io.events].count("watchdog") == 1 and node.holding
        present = node.driver.packets.read4ByteTxRx(node.driver.port, 1, dx.PRESENT_POSITION[0])[0]
        goal = node.driver.packets.read4ByteTxRx(node.driver.port, 1, dx.GOAL_POSITION[0])[0]
        assert abs(goal - present) < 20  # ticks: held where it is, not driven on to the last target
        node.close()
