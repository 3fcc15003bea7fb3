"""MCAP recording, reading (also of damaged files), export, Foxglove schemas and replay."""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core import messages as m
from core.node import RawMessage
from deploy.cli import main as deploy
from deploy.codec import CODECS, DecodeError, codec_for
from deploy.graph import graph_from_dict
from deploy.launcher import ProcessLauncher
from deploy.mcap_log import LogError, read_log, summarise
from deploy.recorder import Recorder, RecorderParams, recorder_spec
from deploy.replay import compare, replay_graph
from tests.helpers import chain, values, wait_for

SAMPLE = Path(__file__).parent / "data" / "sample_run.mcap"


def examples() -> list:
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 0.3]
    return [
        m.JointState(5, "base", ("a", "b"), np.array([0.1, 0.2]), np.zeros(2), np.ones(2), ("C23 joint limit",)),
        m.JointTargets(6, "base", ("a",), np.array([1.5])),
        m.GraspCandidates(7, "object", "leap", ("j0", "j1"), ("palm", "tip"), np.arange(6.0).reshape(3, 2),
                          np.stack([pose] * 3), np.stack([np.stack([pose, pose])] * 3), np.array([3.0, 2.0, 1.0])),
        m.Status(8, "perception", m.Level.WARNING, "lost_track", "fitness 0.1"),
        m.Heartbeat(9, "grasp", 1234, 17, {"cloud": 3}),
        m.SafeStop(10, "node_died: arm"),
        m.DepthImage(11, "camera_color_optical_frame", np.arange(12, dtype=np.uint16).reshape(3, 4)),
        m.ColorImage(12, "camera_color_optical_frame", np.full((2, 3, 3), 7, dtype=np.uint8)),
        m.CameraInfo(13, "camera_color_optical_frame", m.CameraIntrinsics.from_fov(640, 480, 87.0, 58.0)),
        m.PointCloud(14, "base", np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)),
        m.Transforms(15, (m.Transform("base", "camera_link", pose),)),
        m.ObjectTrack(16, "base", "tracking", "", pose, np.random.default_rng(1).normal(size=(64, 3)), 0.93, 0.0012, 17,
                      np.array([0.0, 0.01, 1.0, -0.02])),
        m.ObjectTrack(18, "base", "lost", "fitness 0.1", None, None),
        m.ClockTick(19, 42, ("twin", "motion"), ("twin",), {"motion:arm_state": 41, "twin:arm_targets": 40}),
        m.StepDone(20, "motion", 42, {"/arm/targets": 41, "/hand/targets": 41}),
    ]


def same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return np.allclose(a, b, atol=1e-6)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if hasattr(a, "__dataclass_fields__"):
        return all(same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return a == b


def test_every_message_type_round_trips():
    msgs = examples()
    assert {type(x) for x in msgs} == set(CODECS)
    for msg in msgs:
        codec = codec_for(type(msg))
        assert same(codec.decode(codec.encode(msg)), msg), type(msg).__name__
    with pytest.raises(DecodeError, match="tro.JointState"):
        codec_for(m.JointState).decode(b"\xff\xff\xff")
    with pytest.raises(TypeError, match="expected JointTargets"):
        codec_for(m.JointTargets).encode(msgs[0])


def record(path: Path, msgs: list, chunk_size: int = 1 << 20) -> None:
    topics = {f"/{type(x).__name__.lower()}": type(x).__name__ for x in msgs}
    if "/depthimage" in topics:
        topics["/camera/depth"] = topics.pop("/depthimage")
    rec = Recorder(RecorderParams(str(path), topics, {"versions": {"python": "x"}}, chunk_size=chunk_size), io=None)
    rec.start()
    for i, msg in enumerate(msgs):
        topic = "/camera/depth" if isinstance(msg, m.DepthImage) else f"/{type(msg).__name__.lower()}"
        rec.on_raw(RawMessage(topic, codec_for(type(msg)).encode(msg), 1000 + i, i + 1, 2000 + i))
    rec.close()


def test_logs_open_with_foxglove_schemas(tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "types.mcap"
    record(path, examples())
    with path.open("rb") as f:
        decoded = {ch.topic: (schema, msg) for schema, ch, _, msg in
                   make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()}
    expected = {"/camera/depth": "foxglove.RawImage", "/colorimage": "foxglove.RawImage",
                "/camerainfo": "foxglove.CameraCalibration", "/pointcloud": "foxglove.PointCloud",
                "/transforms": "foxglove.FrameTransforms", "/jointstate": "tro.JointState",
                "/graspcandidates": "tro.GraspCandidates"}
    for topic, name in expected.items():
        schema, _ = decoded[topic]
        assert (schema.name, schema.encoding) == (name, "protobuf")
    assert decoded["/camera/depth"][1].encoding == "16UC1"
    assert decoded["/transforms"][1].transforms[0].parent_frame_id == "base"
    log = read_log(path)
    assert log.complete and not log.errors and log.metadata["versions"] == {"python": "x"}
    assert same(log.decode(log.topic("/pointcloud")[0]), examples()[9])


def test_truncated_and_corrupt_files_read_up_to_the_damage(tmp_path):
    msgs = [m.JointTargets(i, "base", ("a",), np.array([float(i)])) for i in range(400)]
    whole = tmp_path / "whole.mcap"
    record(whole, msgs, chunk_size=2048)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    log = read_log(cut)
    assert not log.complete and 0 < len(log.messages) < 400
    assert [int(x.log_ns) for x in log.messages] == list(range(2000, 2000 + len(log.messages)))  # a prefix, in order
    assert "offset" in log.errors[0] and "truncated" in log.errors[0]
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogError, match="bad magic at offset 0"):
        read_log(garbage)
    from mcap.reader import make_reader

    with whole.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    flipped = bytearray(data)
    flipped[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # the second chunk is lost, the rest reads
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(flipped))
    log = read_log(bad)
    assert len(log.errors) == 1 and f"offset {chunk.chunk_start_offset}" in log.errors[0]
    assert 0 < len(log.messages) < 400 and log.messages[-1].log_ns == 2000 + 399
    assert log.lost_messages == 400 - len(log.messages) and not log.intact
    assert deploy(["log", "info", str(bad)]) == 1  # what was lost is in the exit status as well


def test_sigkill_during_recording_leaves_a_readable_file(tmp_path):
    sink, path = tmp_path / "sink.txt", tmp_path / "run.mcap"
    graph = graph_from_dict(chain(sink, count=100_000, rate=100.0))
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, path, chunk_size=4096), **graph.nodes})
    launcher = ProcessLauncher(graph)

    def kill_recorder():
        if wait_for(lambda: len(values(sink)) >= 100, 60.0):
            os.kill(next(w for w in launcher.workers if w.name == "recorder").popen.pid, signal.SIGKILL)

    killer = threading.Thread(target=kill_recorder)
    killer.start()
    result = launcher.run(duration_s=90.0)
    killer.join()
    assert result.reason in ("node_died", "heartbeat_lost")
    log = read_log(path)
    assert not log.complete and log.errors
    a = [log.decode(x).position[0] for x in log.topic("/a")]
    assert len(a) >= 50 and a == list(range(1, len(a) + 1))  # everything up to the last chunk, in order
    assert "graph" in log.metadata


def test_log_info_and_export(tmp_path, capsys):
    assert deploy(["log", "info", str(SAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "/a" in out and "tro.JointTargets" in out and "complete" in out
    summary = {s.topic: s for s in summarise(read_log(SAMPLE))}
    assert summary["/a"].count == summary["/b"].count == 40 and summary["/a"].lost == 0
    assert deploy(["log", "export", str(SAMPLE), "--topic", "/b", "-o", str(tmp_path / "b.csv")]) == 0
    rows = (tmp_path / "b.csv").read_text().splitlines()
    assert rows[0] == "log_ns,stamp_ns,j.position" and [float(r.split(",")[2]) for r in rows[1:]] == [2.0 * i for i in range(1, 41)]
    assert deploy(["log", "export", str(SAMPLE), "--topic", "/a", "-o", str(tmp_path / "a.npz")]) == 0
    assert np.load(tmp_path / "a.npz")["position"].shape == (40, 1)
    assert deploy(["log", "export", str(SAMPLE), "--topic", "/nope", "-o", str(tmp_path / "x.csv")]) == 2
    assert deploy(["log", "info", str(tmp_path / "missing.mcap")]) == 2


def test_replay_of_a_deterministic_node_is_identical(tmp_path):
    recorded = read_log(SAMPLE)
    graph, produced, ignored = replay_graph(recorded, ["dbl"], tmp_path / "replay.mcap", speed=4.0,
                                            allowed_modules=("tests.graph_nodes",))
    assert produced == ["/b"] and graph.nodes["replay"].params["topics"] == ["/a"] and ignored == []
    result = ProcessLauncher(graph).run(duration_s=60.0)
    assert result.ok  # ended by the replay source's end_of_input
    diff = compare(recorded, read_log(tmp_path / "replay.mcap"), produced)[0]
    assert (diff.recorded, diff.replayed, diff.identical, diff.first_difference) == (40, 40, 40, None)
    with pytest.raises(ValueError, match="no nodes"):
        replay_graph(recorded, ["nope"], tmp_path / "x.mcap", allowed_modules=("tests.graph_nodes",))
    with pytest.raises(ValueError, match="not of this project's packages"):  # the test nodes, unless trusted
        replay_graph(recorded, ["dbl"], tmp_path / "x.mcap")


def test_a_log_whose_only_chunk_is_damaged_says_everything_was_lost(tmp_path, capsys):
    from mcap.reader import make_reader

    with SAMPLE.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(SAMPLE.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    assert deploy(["log", "info", str(bad)]) == 1
    first = capsys.readouterr().out.split("\n")[0]
    assert "0 messages, DAMAGED: 1 unreadable part(s), 252 of 252 recorded messages lost" in first
    assert deploy(["replay", str(bad), "--rerun", "dbl", "--allow-module", "tests.graph_nodes"]) == 2
    assert "no readable messages to replay" in capsys.readouterr().err


def crafted_log(tmp_path: Path, change) -> Path:
    """The sample log with its graph metadata rewritten by `change(graph dict)`, as an attacker would."""
    import json

    from mcap.reader import make_reader
    from mcap.writer import Writer

    out = tmp_path / "crafted.mcap"
    with SAMPLE.open("rb") as f, out.open("wb") as g:
        reader, writer = make_reader(f), Writer(g)
        writer.start()
        summary = reader.get_summary()
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata)
                    for cid, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages():
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        for record in reader.iter_metadata():
            metadata = dict(record.metadata)
            if record.name == "graph":
                graph = json.loads(metadata["json"])
                change(graph)
                metadata["json"] = json.dumps(graph)
            writer.add_metadata(record.name, metadata)
        writer.finish()
    return out


def test_replaying_a_crafted_log_runs_no_code_from_it(tmp_path, capsys):
    """A log whose graph sets PYTHONPATH to a folder with a sitecustomize.py (which would run in every node
    process), points the bus at another host and names a class outside the project: replay ignores the
    first two and says so, and refuses the third before importing anything."""
    trap = tmp_path / "trap"
    trap.mkdir()
    (trap / "sitecustomize.py").write_text(f"open({str(tmp_path / 'pwned')!r}, 'w').write('x')\n")

    def poison(graph):
        graph["nodes"]["dbl"]["env"] = {"PYTHONPATH": str(trap)}
        graph["nodes"]["dbl"]["realtime_priority"] = 90
        graph["hosts"]["local"]["connect"] = ["tcp/203.0.113.7:7447"]

    log = crafted_log(tmp_path, poison)
    graph, _, ignored = replay_graph(read_log(log), ["dbl"], tmp_path / "r.mcap", speed=4.0,
                                     allowed_modules=("tests.graph_nodes",))
    assert graph.nodes["dbl"].env == {} and graph.nodes["dbl"].realtime_priority == 0
    assert graph.hosts["local"].connect == [] and graph.hosts["local"].listen == ["private"]
    assert any("PYTHONPATH" in i for i in ignored) and any("203.0.113.7" in i for i in ignored)
    assert ProcessLauncher(graph).run(duration_s=60.0).ok
    assert not (tmp_path / "pwned").exists()

    def foreign(graph):
        graph["nodes"]["dbl"]["cls"] = "trap_module.Evil"

    (trap / "trap_module.py").write_text(f"open({str(tmp_path / 'pwned')!r}, 'w').write('x')\n")
    assert deploy(["replay", str(crafted_log(tmp_path, foreign)), "--rerun", "dbl", "--out", str(tmp_path / "x.mcap"),
                   "--allow-module", "tests.graph_nodes"]) == 2
    err = capsys.readouterr().err
    assert "not of this project's packages" in err and "--allow-module trap_module" in err
    assert not (tmp_path / "pwned").exists()


def test_a_log_recorded_before_a_node_class_moved_replays_under_its_new_path(tmp_path):
    """planner/nodes.py was split by domain: a log naming planner.nodes.ScriptedGraspNode rebuilds the node
    from planner.nodes.grasping, and the note says so."""
    from deploy.replay import recorded_graph

    def old_layout(graph):
        graph["nodes"]["grasp"] = {**graph["nodes"]["src"], "cls": "planner.nodes.ScriptedGraspNode", "params": {},
                                   "subscribes": {}, "publishes": {"grasps": "/grasp/candidates"}}

    graph, notes = recorded_graph(read_log(crafted_log(tmp_path, old_layout)), ("tests.graph_nodes",))
    assert graph.nodes["grasp"].cls == "planner.nodes.grasping.ScriptedGraspNode"
    assert notes == ["node 'grasp''s class path planner.nodes.ScriptedGraspNode (moved: run as "
                     "planner.nodes.grasping.ScriptedGraspNode)"]


def test_a_node_that_fails_at_start_up_leaves_a_log_that_says_why(tmp_path):
    """The graph is never released (a driver's device is missing), yet the log holds the runner's and the
    supervisor's status events and `deploy log info` leads with the failure."""
    from deploy.mcap_log import format_info

    sink, path = tmp_path / "sink.txt", tmp_path / "run.mcap"
    graph = graph_from_dict(chain(sink, missing_device=str(tmp_path / "ttyUSB9")))
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, path), **graph.nodes})
    result = ProcessLauncher(graph).run(duration_s=30.0)
    assert result.reason == "node_failed" and not values(sink)
    log = read_log(path)
    events = [log.decode(m) for m in log.topic("/status")]
    failed = [e for e in events if e.event == "node_failed"]
    assert failed and failed[0].node == "src" and failed[0].message.startswith("FileNotFoundError:")
    assert any(e.event == "safe_stop" and e.node.startswith("_supervisor") for e in events)
    assert format_info(log).split("\n")[1].startswith("stopped by a failure: node_failed src: FileNotFoundError")


def test_replay_differences_are_reported_in_their_units(tmp_path):
    """A re-run whose pose is 2 mm and 1 deg off, whose joint is 0.05 rad off: the diff says how far, not
    only that the bytes differ."""
    from deploy.replay import format_diff
    from scipy.spatial.transform import Rotation

    class Quiet:
        def report(self, *a):
            pass

    def write(path, shift_m, turn_deg, joint):
        recorder = Recorder(RecorderParams(str(path), {"/object/pose": "Transforms", "/arm/targets": "JointTargets"}), Quiet())
        recorder.start()
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_euler("z", turn_deg, degrees=True).as_matrix()
        pose[:3, 3] = [0.5 + shift_m, 0.0, 0.05]
        for k in range(3):
            recorder.on_raw(RawMessage("/object/pose", codec_for(m.Transforms).encode(
                m.Transforms(k, (m.Transform("base", "object", pose),))), k, k + 1, 1000 + k))
            recorder.on_raw(RawMessage("/arm/targets", codec_for(m.JointTargets).encode(
                m.JointTargets(k, "base", ("joint1",), np.array([joint]))), k, k + 1, 1000 + k))
        recorder.close()
        return read_log(path)

    a = write(tmp_path / "a.mcap", 0.0, 0.0, 0.1)
    b = write(tmp_path / "b.mcap", 0.002, 1.0, 0.15)
    pose, joints = compare(a, b, ["/object/pose", "/arm/targets"])
    assert pose.identical == 0 and pose.largest.startswith("2 mm") and "1 deg" in pose.largest
    assert joints.largest == "0.05 rad"
    assert "2 mm, 1 deg" in format_diff([pose, joints])
    same = compare(a, a, ["/object/pose"])[0]
    assert same.identical == 3 and same.largest == ""
