"""Replay: run chosen nodes again on recorded inputs.

`deploy replay run.mcap --rerun perception,grasp` rebuilds the recorded graph
from the log's metadata, keeps only the re-run nodes, feeds them every other
recorded topic at the recorded pace (`--speed`, `--start/--end` in seconds
from the start of the log), records everything to a new MCAP and compares the
re-run nodes' outputs with the recorded ones, topic by topic. A deterministic
node (stamps taken from its inputs) reproduces its outputs byte for byte.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from core.messages import Level
from core.node import END_OF_INPUT, Node
from deploy.graph import SYSTEM_PREFIX, GraphConfig, NodeSpec
from deploy.mcap_log import RunLog, read_log

@dataclass(frozen=True)
class ReplaySourceParams:
    path: str
    topics: list[str]
    speed: float = 1.0
    start_s: float = 0.0
    end_s: float = 0.0
    """0 = to the end."""
    drain_s: float = 1.0
    """After the last message, time for re-run nodes to finish before the graph stops."""


class ReplaySource(Node):
    """Publishes recorded payloads unchanged, paced by their log times."""

    Params = ReplaySourceParams

    def start(self) -> None:
        if self.params.speed <= 0:
            raise ValueError(f"replay speed must be > 0, got {self.params.speed}")
        log = read_log(Path(self.params.path))
        chosen = set(self.params.topics)
        msgs = [m for m in log.messages if m.topic in chosen]
        t0 = log.messages[0].log_ns if log.messages else 0
        lo, hi = t0 + int(self.params.start_s * 1e9), t0 + int(self.params.end_s * 1e9)
        self.queue = [m for m in msgs if m.log_ns >= lo and (self.params.end_s <= 0 or m.log_ns <= hi)]
        self.index = 0
        self.started = None
        self.finished_at = None

    def raw_outputs(self) -> list[str]:
        return list(self.params.topics)

    def tick(self, now_ns: int) -> None:
        if not self.queue:
            self._finish(now_ns)
            return
        if self.started is None:
            self.started = time.monotonic()
        elapsed = (time.monotonic() - self.started) * self.params.speed
        first = self.queue[0].log_ns
        while self.index < len(self.queue) and (self.queue[self.index].log_ns - first) / 1e9 <= elapsed:
            m = self.queue[self.index]
            self.io.publish_raw(m.topic, m.payload)
            self.index += 1
        if self.index == len(self.queue):
            self._finish(now_ns)

    def _finish(self, now_ns: int) -> None:
        if self.finished_at is None:
            self.finished_at = time.monotonic()
        elif time.monotonic() - self.finished_at >= self.params.drain_s:
            self.io.report(Level.INFO, END_OF_INPUT, f"replayed {self.index} messages")
            self.finished_at = float("inf")  # report once


def recorded_graph(log: RunLog, allowed_modules: tuple[str, ...] = ()) -> tuple[GraphConfig, list[str]]:
    """The graph the log was recorded with, node classes that moved since (MOVED_CLASSES) at their new paths,
    and a note per moved one; every node class checked against this project's packages and `allowed_modules`
    before any is imported (validating a graph imports its classes)."""
    from deploy.graph import parse_graph, validate

    if "graph" not in log.metadata:
        raise ValueError(f"{log.path}: no graph metadata (not recorded by deploy run?)")
    source = f"{log.path}:metadata/graph"
    try:
        data = json.loads(log.metadata["graph"]["json"])
    except (KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{source}: not a graph record ({exc})") from None
    graph = parse_graph(data, source)
    notes = [f"node {n!r}'s class path {spec.cls} (moved: run as {MOVED_CLASSES[spec.cls]})"
             for n, spec in graph.nodes.items() if spec.cls in MOVED_CLASSES]
    graph = replace(graph, nodes={n: replace(spec, cls=MOVED_CLASSES.get(spec.cls, spec.cls))
                                  for n, spec in graph.nodes.items()})
    for n, spec in graph.nodes.items():
        if not _trusted(spec.cls, allowed_modules):
            raise ValueError(f"the log's node {n!r} is of class {spec.cls!r}, not of this project's packages "
                             f"({', '.join(PROJECT_PACKAGES)}): replay does not import code a log names (trust its "
                             f"module with --allow-module {spec.cls.rpartition('.')[0]})")
    validate(graph, source)
    return graph, notes


MOVED_CLASSES = {
    "planner.nodes.MotionNode": "planner.nodes.motion.MotionNode",
    "planner.nodes.GraspModelNode": "planner.nodes.grasping.GraspModelNode",
    "planner.nodes.ScriptedGraspNode": "planner.nodes.grasping.ScriptedGraspNode",
}
"""Node classes that moved (planner/nodes.py split by domain): the path a log recorded -> today's."""

PROJECT_PACKAGES = ("deploy", "perception", "planner", "drivers", "sim_twin")
"""Node classes of these packages are this project's own: the only ones replay imports unasked."""


def _trusted(cls: str, allowed_modules: tuple[str, ...]) -> bool:
    module = cls.rpartition(".")[0]
    return module.split(".")[0] in PROJECT_PACKAGES or any(module == m or module.startswith(m + ".") for m in allowed_modules)


def replay_graph(log: RunLog, rerun: list[str], out: Path, speed: float = 1.0, start_s: float = 0.0,
                 end_s: float = 0.0, allowed_modules: tuple[str, ...] = ()) -> tuple[GraphConfig, list[str], list[str]]:
    """The graph that re-runs `rerun` on the log's other topics, the topics whose outputs are compared, and
    what of the log was ignored (environment, scheduling, endpoints). A node class outside this project's
    packages and `allowed_modules` is refused before anything is imported."""
    from deploy.graph import ClockSpec, HostSpec
    from deploy.recorder import recorder_spec

    graph, ignored = recorded_graph(log, allowed_modules)
    if not log.messages:
        raise ValueError(f"{log.path}: no readable messages to replay" + (f" ({len(log.errors)} unreadable part(s))"
                                                                          if log.errors else ""))
    unknown = [n for n in rerun if n not in graph.nodes]
    if unknown:
        raise ValueError(f"no nodes {unknown} in the recorded graph (nodes: {sorted(graph.nodes)})")
    for n in rerun:
        spec = graph.nodes[n]
        if spec.env:
            ignored.append(f"{n}: env {', '.join(f'{k}={v}' for k, v in sorted(spec.env.items()))}")
        if spec.realtime_priority or spec.cpus:
            ignored.append(f"{n}: scheduling (priority {spec.realtime_priority}, cpus {spec.cpus})")
    endpoints = [e for h in graph.hosts.values() for e in (*h.listen, *h.connect) if e not in ("private", "tcp/127.0.0.1:0")]
    if endpoints:
        ignored.append(f"hosts' endpoints {', '.join(endpoints)}")
    types = graph.topic_types()
    produced = [t for n in rerun for t in graph.nodes[n].publishes.values()]
    recorded_topics = {m.topic for m in log.messages}
    feed = sorted(t for t in recorded_topics if t not in produced and not t.startswith(SYSTEM_PREFIX)
                  and t in types and t != "/status" and t != "/safety/stop")
    nodes: dict[str, NodeSpec] = {n: replace(graph.nodes[n], host="local", env={}, realtime_priority=0, cpus=[],
                                             process="") for n in rerun}
    nodes["replay"] = NodeSpec(cls="deploy.replay.ReplaySource", rate_hz=200.0, params=dict(
        path=str(log.path), topics=feed, speed=speed, start_s=start_s, end_s=end_s))
    # the replay source paces the recorded messages by their log times: a lockstep graph replays on the wall
    # clock (its re-run nodes stamp from their inputs, which carry the simulated times)
    replayed = replace(graph, name=f"{graph.name}_replay", nodes=nodes, hosts={"local": HostSpec()},
                       external_topics={t: types[t] for t in feed}, clock=ClockSpec())
    replayed = replace(replayed, nodes={"recorder": recorder_spec(replayed, out), **replayed.nodes})
    return replayed, produced, ignored


@dataclass(frozen=True)
class TopicDiff:
    topic: str
    recorded: int
    replayed: int
    identical: int
    first_difference: int | None
    """Index of the first message that differs (or is missing), None if all match."""
    largest: str = ""
    """The largest difference of the messages paired by index, in the message's units (mm / deg / rad), for
    poses, joints and clouds; empty for other types or when all match."""


def _difference(a, b) -> dict[str, float]:
    """How far apart two decoded messages of one type are: poses in mm and deg, joints in rad, points in mm."""
    def poses(m):
        if hasattr(m, "transforms"):
            return [t.matrix for t in m.transforms]
        if getattr(m, "pose", None) is not None:
            return [m.pose]
        return []

    out = {}
    pa, pb = poses(a), poses(b)
    if pa and len(pa) == len(pb):
        out["mm"] = max(1e3 * float(np.linalg.norm(x[:3, 3] - y[:3, 3])) for x, y in zip(pa, pb))
        cos = [(np.trace(x[:3, :3].T @ y[:3, :3]) - 1) / 2 for x, y in zip(pa, pb)]
        out["deg"] = max(float(np.degrees(np.arccos(np.clip(c, -1, 1)))) for c in cos)
    for field in ("position", "joints"):
        x, y = getattr(a, field, None), getattr(b, field, None)
        if x is not None and y is not None and np.shape(x) == np.shape(y):
            out["rad"] = float(np.abs(np.asarray(x) - np.asarray(y)).max()) if np.size(x) else 0.0
    x, y = getattr(a, "points", None), getattr(b, "points", None)
    if x is not None and y is not None and np.shape(x) == np.shape(y) and np.size(x):
        out["points mm"] = 1e3 * float(np.abs(np.asarray(x) - np.asarray(y)).max())
    return out


def compare(recorded: RunLog, replayed: RunLog, topics: list[str]) -> list[TopicDiff]:
    out = []
    for topic in topics:
        ma, mb = recorded.topic(topic), replayed.topic(topic)
        a, b = [m.payload for m in ma], [m.payload for m in mb]
        same = [x == y for x, y in zip(a, b)]
        first = next((i for i, s in enumerate(same) if not s), None)
        if first is None and len(a) != len(b):
            first = min(len(a), len(b))
        largest: dict[str, float] = {}
        for x, y, equal in zip(ma, mb, same):
            if not equal:
                try:
                    for unit, value in _difference(recorded.decode(x), replayed.decode(y)).items():
                        largest[unit] = max(largest.get(unit, 0.0), value)
                except (KeyError, ValueError):  # a type without a decoder here: counted, not measured
                    break
        text = ", ".join(f"{v:.3g} {u}" for u, v in largest.items())
        out.append(TopicDiff(topic, len(a), len(b), sum(same), first, text))
    return out


def format_diff(diffs: list[TopicDiff]) -> str:
    lines = [f"{'topic':<28} {'recorded':>9} {'replayed':>9} {'identical':>9}  {'first difference':<16}  largest"]
    for d in diffs:
        lines.append(f"{d.topic:<28} {d.recorded:>9} {d.replayed:>9} {d.identical:>9}  "
                     f"{'-' if d.first_difference is None else d.first_difference!s:<16}  {d.largest or '-'}")
    return "\n".join(lines)
