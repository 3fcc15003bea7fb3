"""`deploy run --dry-run` on the hardware graph, every device behind its protocol-level fake or its client
library's stand-in: the LEAP hand on a fake Dynamixel bus (pty), the xArm behind the SDK's stand-in, the
RealSense behind pyrealsense2's; perception, the shipped grasp model, the lift prediction and the planner run,
the drivers connect and report, and no motion command reaches a driver - the log holds what would have been
sent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from deploy.cli import main as deploy
from deploy.mcap_log import read_log, status_events
from drivers.fake_dynamixel import FakeDynamixelBus

GRAPH = Path(__file__).resolve().parents[1] / "configs" / "graphs" / "grasp_xarm7_leap.yaml"


def test_a_hardware_dry_run_plans_on_the_fakes_and_moves_nothing(tmp_path, capsys):
    spec = yaml.safe_load(GRAPH.read_text())
    spec["hosts"] = {"local": {"listen": ["private"]}}  # not the lab's fixed socket: a real run may hold it
    # on a loaded 2-core machine: the motion node's start-up (IK, collision model), a 100 Hz driver's heartbeat
    spec["startup_timeout_s"], spec["heartbeat_timeout_s"] = 90.0, 10.0
    spec["nodes"]["arm"]["class"] = "tests.graph_nodes.XArmNodeOnFakeController"
    spec["nodes"]["camera"]["class"] = "tests.graph_nodes.RealSenseNodeOnFakeCamera"
    log_path = tmp_path / "dry.mcap"
    with FakeDynamixelBus() as bus:
        spec["nodes"]["hand"]["params"]["driver"]["port"] = bus.port
        graph = tmp_path / "lab_on_fakes.yaml"
        graph.write_text(yaml.safe_dump(spec))
        # the run ends by itself after the first attempt, however long the machine takes to plan it; the
        # duration only bounds a run that plans nothing
        assert deploy(["run", "--graph", str(graph), "--dry-run", "--duration", "300", "--log", str(log_path)]) == 0
    assert "no driver receives them" in capsys.readouterr().out
    log = read_log(log_path)
    assert not log.topic("/arm/targets") and not log.topic("/hand/targets")  # nothing reached a driver
    planned = [log.decode(m).position for m in log.topic("/dry_run/arm/targets")]
    assert len(planned) > 50 and np.abs(np.array(planned) - planned[0]).max() > 0.05  # the approach was planned
    for topic in ("/arm/state", "/hand/state"):  # the drivers read and reported, and nothing moved
        states = [log.decode(m).position for m in log.topic(topic)]
        assert len(states) > 50 and np.abs(states[-1] - states[0]).max() < 0.01, topic
    assert log.topic("/object/pose")  # perception found the box in the fake camera's depth
    assert log.topic("/grasp/candidates")  # the model proposed grasps on its points
    events = [e for e in status_events(log) if e.node == "motion"]
    predicted = [e.message for e in events if e.event in ("lift_prediction", "lift_predicted")]
    # the lift was simulated on the solid completed from the camera's view: the motion node found the camera
    assert predicted and not any("no object cloud or camera pose" in m for m in predicted), predicted
    assert any(e.event == "grasp_selected" for e in events)
    # the arm stayed put, so the approach timed out, and that attempt's end stopped the run (not the duration):
    # no second attempt was started
    assert [e.event for e in events if e.event in ("grasp_selected", "grasp_failed")] == ["grasp_selected",
                                                                                           "grasp_failed"]
    assert "approach timed out" in next(e.message for e in events if e.event == "grasp_return")
