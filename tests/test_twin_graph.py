"""The twin graph end to end, one OS process per node: a scripted grasp is
ranked, planned, executed and verified; the run log holds the whole story."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core.config_loader import ConfigError
from deploy.cli import main as deploy
from deploy.cli.common import GRAPHS, TWIN_GRAPH
from deploy.episodes import run_episode
from deploy.graph import load_graph
from deploy.mcap_log import read_log, status_events, summarise


def test_twin_graph_grasps_and_lifts_the_same_way_every_time(tmp_path):
    """In lockstep the episode is reproducible: run twice, the same phases at the same simulated times and
    the object on the same trajectory (within 1 mm; in practice identical)."""
    runs = [run_episode(load_graph(GRAPHS / "twin_scripted_grasp.yaml"), tmp_path / f"run{k}.mcap") for k in range(2)]
    phases = [[(e.stamp_ns, e.event) for e in r.result.events if e.node == "motion"] for r in runs]
    assert phases[0] == phases[1] and runs[0].verdict == runs[1].verdict
    logs = [read_log(tmp_path / f"run{k}.mcap") for k in range(2)]
    truth = [{m.stamp_ns: m.transforms[0].matrix[:3, 3] for m in map(log.decode, log.topic("/twin/object_truth"))}
             for log in logs]
    common = sorted(set(truth[0]) & set(truth[1]))
    assert len(common) > 0.9 * max(map(len, truth))
    assert max(float(np.linalg.norm(truth[0][t] - truth[1][t])) for t in common) < 1e-3

    episode, log = runs[0], logs[0]
    result = episode.result
    assert result.ok and episode.verdict == "lifted" and episode.attempts == 1
    phases = [e.event for e in result.events if e.node == "motion" and e.event.startswith("grasp_")]
    assert phases[-6:] == ["grasp_approach", "grasp_grasp", "grasp_close", "grasp_lift", "grasp_hold", "grasp_done"]
    assert [e.event for e in result.events if e.node == "motion"][-2:] == ["verdict", "end_of_input"]
    assert not [e for e in result.events if e.event.startswith("command_rejected")]

    assert log.complete and not log.errors
    topics = {s.topic: s for s in summarise(log)}
    for topic in ("/arm/state", "/hand/state", "/arm/targets", "/hand/targets", "/camera/depth", "/tf",
                  "/grasp/candidates", "/twin/object_truth", "/status", "/object/track", "/object/pose"):
        assert topics[topic].count > 0, topic
    assert topics["/camera/depth"].schema == "foxglove.RawImage" and topics["/tf"].schema == "foxglove.FrameTransforms"
    tracks = [t for t in (log.decode(m) for m in log.topic("/object/track")) if t.state != "no_input"]
    assert tracks and tracks[0].state == "initialised" and tracks[0].points.shape == (512, 3)
    closing = next(e.stamp_ns for e in result.events if e.event == "grasp_close")
    before = [t.state for t in tracks[1:] if t.stamp_ns < closing]  # the object stands still until the hand closes
    assert before and all(state == "tracking" for state in before), before
    heights = [log.decode(m).transforms[0].matrix[2, 3] for m in log.topic("/twin/object_truth")]
    assert heights[-1] - heights[0] > 0.09  # lifted and still held when the run ended
    static = log.decode(log.topic("/tf")[0])
    assert {(t.parent, t.child) for t in static.transforms} == {("link_base", "camera_depth_optical_frame"), ("link7", "base")}
    assert any(e.event == "grasp_ranking" for e in status_events(log))


@pytest.mark.slow
def test_twin_pipeline_with_the_grasp_model_runs_to_a_verdict(tmp_path):
    """The whole pipeline (`make demo`): twin depth -> perception -> the shipped T(R,O) model with AB-TTA
    (first update conditioned on the approach) -> whole-body IK ranking -> execution, to the motion node's
    verdict. The chain is what is asserted; whether the grasp holds is measured by bench/pipeline.py
    (docs/benchmarks.md). ~30 s on 2 cores."""
    from deploy.cli.common import GRAPHS

    path = tmp_path / "run.mcap"
    episode = run_episode(load_graph(GRAPHS / "twin_tro_grasp.yaml"), path)
    motion = [f"{e.event}: {e.message}" for e in episode.result.events if e.node == "motion" and e.event != "grasp_ranking"]
    assert episode.result.ok and episode.verdict != "none", motion
    assert episode.attempts >= 1 and any(m.startswith("grasp_close") for m in motion), motion  # executed to the close
    assert not [e for e in episode.result.events if e.event.startswith("command_rejected")]
    log = read_log(path)
    candidates = [log.decode(m) for m in log.topic("/grasp/candidates")]
    assert candidates and candidates[0].joints.shape == (16, 16) and candidates[0].frame_id == "object"
    tracks = [log.decode(m) for m in log.topic("/object/track")]
    assert any(t.state == "tracking" for t in tracks)


def test_a_setting_that_needs_an_unwired_input_is_refused(tmp_path):
    """complete_view mirrors the view from the camera's pose, which only the tf input brings: without it the
    setting would do nothing, silently, so the graph says what to wire."""
    from deploy.cli.common import GRAPHS

    text = (GRAPHS / "twin_tro_grasp.yaml").read_text()
    assert "complete_view" not in text
    completed = text.replace("params: {count: 16, closed_loop: true,", "params: {count: 16, complete_view: true, closed_loop: true,")
    assert completed != text
    path = tmp_path / "completed.yaml"
    path.write_text(completed)
    with pytest.raises(ConfigError, match=r"nodes\.grasps\.subscribes.*complete_view.*subscribe its 'tf' input"):
        load_graph(path)
    path.write_text(completed.replace("subscribes: {track: /object/track}", "subscribes: {track: /object/track, tf: /tf}"))
    assert load_graph(path).nodes["grasps"].subscribes["tf"].topic == "/tf"


def test_hardware_graph_is_wired(capsys, tmp_path):
    from deploy.cli.common import GRAPHS

    tro = load_graph(GRAPHS / "twin_tro_grasp.yaml")  # the full twin pipeline (`deploy run --twin`)
    assert tro.nodes["grasps"].cls == "planner.nodes.grasping.GraspModelNode"
    assert tro.nodes["motion"].subscribes["object_pose"].topic == "/object/pose"
    graph = load_graph(GRAPHS / "grasp_xarm7_leap.yaml")  # classes, ports, topics and types check out
    assert {graph.nodes[n].cls for n in ("arm", "hand", "camera")} == {
        "drivers.nodes.XArmNode", "drivers.nodes.LeapHandNode", "perception.nodes.RealSenseNode"}
    allegro = load_graph(GRAPHS / "grasp_xarm7_allegro.yaml")
    assert allegro.nodes["hand"].cls == "drivers.nodes.AllegroHandNode"
    from deploy.graph import node_class

    hands = {allegro.node_params(n, node_class(s.cls)).get("hand") for n, s in allegro.nodes.items()}
    assert allegro.hand == "allegro" and hands == {"allegro", None}  # set once, every node with a hand has it
    moved = replace(graph, hand="allegro")  # what --hand does
    assert moved.node_params("motion", node_class(graph.nodes["motion"].cls))["hand"] == "allegro"
    twice = tmp_path / "twice.yaml"  # a node that sets the hand again, beside the graph's
    twice.write_text((GRAPHS / "grasp_xarm7_leap.yaml").read_text().replace("params: {control_hz: 100,",
                                                                             "params: {hand: allegro, control_hz: 100,"))
    with pytest.raises(ConfigError, match="the graph sets hand: leap once"):
        load_graph(twice)
    assert allegro.hosts["local"].listen == graph.hosts["local"].listen  # `deploy estop` finds either
    assert deploy(["run", "--hand", "shadow", "--no-log"]) == 2
    assert "no hardware graph for xarm7 + shadow" in capsys.readouterr().err
    assert deploy(["run", "--twin", "--hand", "nope", "--no-log", "--duration", "1"]) == 2
    assert "unknown hand 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("hand", ["leap", "allegro"])
def test_the_hardware_graph_runs_the_pipeline_the_twin_measures(hand):
    """`deploy run --robot xarm7 --hand H` plans as `deploy run --twin` (bench/pipeline.py's graph) does:
    perception, the grasp model and the motion node with the same classes, params and inputs; only what the
    clock and the camera dictate differs (the twin's 120 Hz state, its camera's frame name), and a lab run goes
    on after the verdict (stopping it disables the hand, which would drop what it holds)."""
    from deploy.graph import node_class

    twin = replace(load_graph(TWIN_GRAPH), hand=hand)
    lab = load_graph(GRAPHS / f"grasp_xarm7_{hand}.yaml")
    assert lab.hand == hand
    clocked = {"control_hz": (120, 100), "camera_frame": (None, "camera_color_optical_frame"),
               "end_run": (True, None)}  # a twin episode ends at its verdict; the lab's hand holds on
    for node in ("perception", "grasps", "motion"):
        a, b = twin.nodes[node], lab.nodes[node]
        assert a.cls == b.cls and set(a.subscribes) == set(b.subscribes), node
        pa, pb = (g.node_params(node, node_class(a.cls)) for g in (twin, lab))
        for key, (on_twin, on_lab) in clocked.items():
            if key in pa or key in pb:
                assert (pa.pop(key, None), pb.pop(key, None)) == (on_twin, on_lab), (node, key)
        assert pa == pb, node


def test_bringup_puts_the_hand_configs_grasp_in_place_of_the_model():
    """`deploy run --bringup`: the grasp model's node becomes the scripted bring-up grasp on the same topic,
    everything else as the graph says; a graph with no grasp model is refused by name."""
    from deploy.graph import bringup, validate
    from planner.nodes.grasping import ScriptedGraspNode

    lab = load_graph(GRAPHS / "grasp_xarm7_allegro.yaml")
    first = bringup(lab)
    validate(first, GRAPHS / "grasp_xarm7_allegro.yaml")
    grasps = first.nodes["grasps"]
    assert grasps.cls == "planner.nodes.grasping.ScriptedGraspNode" and not grasps.subscribes
    assert grasps.publishes == lab.nodes["grasps"].publishes and grasps.rate_hz > 0
    assert {n: s for n, s in first.nodes.items() if n != "grasps"} == {n: s for n, s in lab.nodes.items() if n != "grasps"}
    assert first.node_params("grasps", ScriptedGraspNode)["hand"] == "allegro"
    with pytest.raises(ValueError, match="no node publishes grasp candidates"):
        bringup(load_graph(GRAPHS / "bus_probe.yaml"))


def test_the_twin_pipeline_takes_the_allegro_hand():
    """`--hand allegro` on the twin pipeline: its grasp node loads the shipped Allegro weights and conditions on
    the Allegro config's own approaches (its palm frame is not LEAP's)."""
    from core.poses import pose_from_xyz_rpy
    from core.robots.config import load_robot_config
    from deploy.cli.common import GRAPHS
    from planner.nodes.grasping import GraspModelNode
    from tests.helpers import Collector

    graph = replace(load_graph(GRAPHS / "twin_tro_grasp.yaml"), hand="allegro")
    params = GraspModelNode.make_params(graph.node_params("grasps", GraspModelNode), GRAPHS / "twin_tro_grasp.yaml",
                                        "grasps.params")
    node = GraspModelNode(params, Collector())
    node.start()
    assert params.hand == "allegro" and set(node.generator.hands) >= {"allegro"}
    expected = [pose_from_xyz_rpy(a.palm_xyz, a.palm_rpy) for a in load_robot_config("allegro", "hand").approaches]
    leap = [pose_from_xyz_rpy(a.palm_xyz, a.palm_rpy) for a in load_robot_config("leap", "hand").approaches]
    palms = np.stack([palm for palm, _ in node.approach_palms])
    np.testing.assert_allclose(palms, np.stack(expected))
    assert not np.allclose(palms[:, :3, :3], np.stack(leap)[:, :3, :3], atol=0.1)


def test_a_dry_run_plans_and_logs_commands_that_no_driver_receives(tmp_path):
    """The twin stands in for the drivers: it runs, reports its joints, and never gets a target; the motion
    node's commands (planned for the bring-up grasp: quick to plan) are in the log under /dry_run."""
    import numpy as np

    from deploy.cli import main as deploy
    from deploy.mcap_log import read_log

    log_path = tmp_path / "dry.mcap"
    assert deploy(["run", "--twin", "--bringup", "--dry-run", "--duration", "4", "--log", str(log_path)]) == 0
    log = read_log(log_path)
    assert not log.topic("/arm/targets") and not log.topic("/hand/targets")
    planned = [log.decode(m).position for m in log.topic("/dry_run/arm/targets")]
    assert len(planned) > 50 and np.abs(planned[-1] - planned[0]).max() > 0.05  # the approach was planned
    states = [log.decode(m).position for m in log.topic("/arm/state")]
    assert len(states) > 50 and np.abs(states[-1] - states[0]).max() < 1e-3  # and nothing moved


@pytest.mark.slow
def test_the_model_pipeline_gives_the_same_episode_twice(tmp_path):
    """The whole pipeline (perception, T(R,O), lift prediction, execution) in lockstep: every message of the
    two runs identical (status texts aside: they quote compute times), so the object's trajectory too."""
    from deploy.cli.common import GRAPHS

    graph = load_graph(GRAPHS / "twin_tro_grasp.yaml")
    logs = []
    for k in range(2):
        run_episode(graph, tmp_path / f"run{k}.mcap")
        logs.append(read_log(tmp_path / f"run{k}.mcap"))
    for topic in ("/object/pose", "/grasp/candidates", "/arm/targets", "/twin/object_truth"):
        a, b = ([m.payload for m in log.topic(topic)] for log in logs)
        assert a and a == b, topic


def test_the_conveyor_graph_moves_its_object_and_follows_it():
    from deploy.cli.common import GRAPHS
    from deploy.graph import node_class, validate
    from planner.motion.config import FollowConfig
    from sim_twin.object_motion import Conveyor

    graph = load_graph(GRAPHS / "twin_tro_conveyor.yaml")
    validate(graph, "twin_tro_conveyor.yaml")
    params = {n: node_class(graph.nodes[n].cls).make_params(graph.node_params(n, node_class(graph.nodes[n].cls)))
              for n in ("twin", "motion")}
    assert params["twin"].objects[0].conveyor == Conveyor(velocity=(0.0, 0.05))
    assert params["motion"].follow == FollowConfig()
    still = load_graph(GRAPHS / "twin_tro_grasp.yaml")  # the resting-object graph waits for rest
    motion = node_class(still.nodes["motion"].cls)
    assert motion.make_params(still.node_params("motion", motion)).follow is None
