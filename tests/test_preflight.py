"""Preflight of the hardware graphs: each device checked through its real client library against the
protocol-level fakes (a Dynamixel bus on a pty, the xArm SDK stand-in behind a listening socket, the
RealSense stand-in), and a lab with nothing connected refused in seconds, without a traceback."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.graph import load_graph
from deploy.preflight import HARDWARE_EXTRA, check_leap, check_realsense, check_xarm, format_checks, graph_checks
from drivers.fake_dynamixel import FakeDynamixelBus
from drivers.fake_xarm import FakeXArmAPI
from perception.fake_realsense import FakeRealSense
from sim_twin.depth_camera import D435_640x480

GRAPH = Path(__file__).resolve().parents[1] / "configs" / "graphs" / "grasp_xarm7_leap.yaml"


@pytest.fixture
def controller_socket():
    """A loopback listener standing for the xArm control box's command port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    yield server.getsockname()[1]
    server.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_missing_extra_a_missing_port_and_an_unreachable_arm_each_say_the_fix(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # as without the hardware extra: import fails
    camera = check_realsense("camera")
    assert [c.status for c in camera] == ["fail"] and camera[0].fix == HARDWARE_EXTRA
    hand = check_leap("hand", "/dev/does-not-exist")
    assert hand[0].status == "fail" and "no such device" in hand[0].detail and "USB adapter" in hand[0].fix
    arm = check_xarm("arm", "127.0.0.1", port=free_port())
    assert arm[0].status == "fail" and "does not answer on TCP" in arm[0].detail and "cable" in arm[0].fix
    table = format_checks(camera + hand + arm)
    assert table.endswith("preflight: 0 of 3 passed, 3 failed") and "fix: pip install" in table


def test_the_grasp_models_weights_are_checked_before_a_run(tmp_path, monkeypatch):
    """The weights a hardware graph's grasp node loads: the shipped ones pass with the hash their card quotes;
    missing, damaged, trained for another hand, or no longer what the card describes each say so and how to
    fix it."""
    import shutil

    from deploy.preflight import check_grasp_model
    from planner.grasp_models import SHIPPED_CHECKPOINTS

    shipped = check_grasp_model("grasps", "tro", "", "allegro")
    assert [c.status for c in shipped] == ["ok"] and "21e744dbe208a200" in shipped[0].detail, shipped
    missing = check_grasp_model("grasps", "tro", str(tmp_path / "none.safetensors"), "leap")
    assert missing[0].status == "fail" and "not found" in missing[0].detail and "params.checkpoint" in missing[0].fix
    damaged = tmp_path / "damaged.safetensors"
    damaged.write_bytes(b"not a checkpoint")
    assert "not a readable safetensors checkpoint" in check_grasp_model("grasps", "tro", str(damaged), "leap")[0].detail
    other = check_grasp_model("grasps", "tro", str(SHIPPED_CHECKPOINTS["tro"]["allegro"]), "leap")
    assert other[0].status == "fail" and "trained for ['allegro'], not leap" in other[0].detail
    assert check_grasp_model("grasps", "dgtr", "", "allegro")[0].status == "fail"  # no shipped DGTR for it
    copy = tmp_path / "tro_leap.safetensors"  # a shipped file that is no longer the card's
    shutil.copy(SHIPPED_CHECKPOINTS["tro"]["leap"], copy)
    copy.with_suffix(".md").write_text("- sha256: `" + "0" * 64 + "`\n")
    monkeypatch.setitem(SHIPPED_CHECKPOINTS["tro"], "leap", copy)
    changed = check_grasp_model("grasps", "tro", "", "leap")
    assert changed[0].status == "warn" and "is not the weights tro_leap.md describes" in changed[0].detail


def test_an_arm_in_error_is_named_with_the_recovery(controller_socket):
    def broken(ip):
        api = FakeXArmAPI(ip, is_radian=True, do_not_open=True)
        api.inject_error(31)
        return api

    arm = check_xarm("arm", "127.0.0.1", port=controller_socket, api_factory=broken)
    assert arm[0].status == "fail" and "error" in arm[0].detail and "deploy robot recover" in arm[0].fix


def test_a_good_setup_passes_every_check(controller_socket, tmp_path):
    import yaml

    spec = yaml.safe_load(GRAPH.read_text())
    spec["nodes"]["arm"]["params"]["driver"]["ip"] = "127.0.0.1"
    with FakeDynamixelBus() as bus:
        spec["nodes"]["hand"]["params"]["driver"]["port"] = bus.port
        path = tmp_path / "lab.yaml"
        path.write_text(yaml.safe_dump(spec))
        rs = FakeRealSense(np.full((480, 640), 0.8), D435_640x480)
        checks = graph_checks(load_graph(path), rs=rs, xarm_api_factory=lambda ip: FakeXArmAPI(ip, do_not_open=True),
                              xarm_port=controller_socket)
    assert [c.status for c in checks] == ["ok"] * len(checks), format_checks(checks)
    items = " ".join(c.item for c in checks)
    assert "xArm at 127.0.0.1" in items and "LEAP hand motors" in items and "RealSense" in items
    assert "grasps: tro weights for leap" in items
    assert any("16/16 motors answer" in c.detail for c in checks)


def test_run_on_hardware_with_nothing_connected_refuses_before_starting_without_a_traceback():
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--robot", "xarm7", "--hand", "leap",
                          "--duration", "10", "--no-log"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stdout + out.stderr
    assert "preflight:" in out.stdout and "not starting grasp_xarm7_leap" in out.stderr
    assert "[SDK]" not in out.stdout  # the xArm SDK's own log lines are not printed
    # refused by the checks, each bounded by its own device timeout: no node was started, so the run's 10 s
    # were never spent (no timing asserted: a loaded machine only makes the checks slower)
    assert "recording to" not in out.stdout and "stopped:" not in out.stdout
    lines = out.stdout.splitlines()
    fixes = [lines[k + 1].strip() for k, line in enumerate(lines[:-1]) if line.startswith("[FAIL]")]
    assert fixes and all(f.startswith("fix: ") for f in fixes)  # each failure says how to mend it
    doctor = subprocess.run([sys.executable, "-m", "deploy.cli", "doctor"], capture_output=True, text=True, timeout=60)
    assert doctor.returncode == 1 and "preflight:" in doctor.stdout and "Traceback" not in doctor.stderr
