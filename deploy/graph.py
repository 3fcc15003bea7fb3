"""Graph declaration: nodes, their ports wired to topics, rates, and where
each node runs (process group, host). Loaded from YAML (configs/graphs/) into
typed dataclasses and checked before anything starts: unknown classes or
ports, a topic with two publishers or with mismatched message types, and
subscriptions nobody feeds all fail with the file and field named.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from core.config_loader import ConfigError, from_dict, load_yaml

SYSTEM_PREFIX = "/_graph/"
HEARTBEAT_TOPIC = SYSTEM_PREFIX + "heartbeat"
STATUS_TOPIC = "/status"
SAFE_STOP_TOPIC = "/safety/stop"
CLOCK_TOPIC = SYSTEM_PREFIX + "clock"
STEP_DONE_TOPIC = SYSTEM_PREFIX + "step_done"


@dataclass(frozen=True)
class Subscription:
    topic: str
    queue: Literal["latest", "fifo"] = "latest"
    """latest: a slow consumer skips stale messages (sensors, targets); fifo: every message matters."""
    depth: int = 100
    """FIFO capacity; when full the oldest message is dropped and counted."""


@dataclass(frozen=True)
class NodeSpec:
    cls: str
    """Python class path, e.g. sim_twin.nodes.TwinNode."""
    params: dict[str, Any] = field(default_factory=dict)
    publishes: dict[str, str] = field(default_factory=dict)
    """output port -> topic"""
    subscribes: dict[str, Subscription] = field(default_factory=dict)
    """input port -> subscription"""
    rate_hz: float = 0.0
    """tick() rate; 0 = the node only reacts to messages."""
    process: str = ""
    """OS process group; nodes naming the same group share a process (default: one per node)."""
    host: str = "local"
    heartbeat_timeout_s: float = 0.0
    """This node's silence limit (0 = the graph's); raise it for a node whose callbacks run long
    (a grasp model sampling on a CPU)."""
    realtime_priority: int = 0
    """SCHED_FIFO priority (1-98) of this node's thread; 0 = normal scheduling. Needs root or an
    rtprio limit (/etc/security/limits.conf); without one the node warns and runs unprioritised."""
    cpus: list[int] = field(default_factory=list)
    """CPU cores this node's thread may run on (empty = any): keep a control loop off the model's core."""
    env: dict[str, str] = field(default_factory=dict)
    """Environment variables of the node's OS process (nodes sharing a process must agree), e.g.
    OMP_NUM_THREADS, read by native libraries when they load. Not applied by the in-process ThreadLauncher."""


@dataclass(frozen=True)
class TLSSpec:
    """Mutual TLS between hosts: every host has a certificate signed by the lab's own CA and accepts only
    peers that show one (PEM files; the key readable by this user alone)."""

    root_ca: str
    """The CA certificate that signed every host's certificate."""
    certificate: str
    """This host's certificate (its name or address in the subject alternative names; its common name the
    host's name in the graph: peers' routers allow it to publish its own nodes' topics by that name)."""
    private_key: str
    """This host's private key."""


@dataclass(frozen=True)
class HostSpec:
    listen: list[str] = field(default_factory=lambda: ["private"])
    """Zenoh endpoints this host's supervisor listens on. Default `private`: a Unix socket in a folder only
    this user may enter (deploy/transport.py); `private:fixed` names it by the graph, so `deploy estop`
    finds it; `tls/<address>:<port>` with `tls` set reaches other hosts and lets in only those with a
    certificate of the lab's CA; other TCP endpoints off loopback need `deploy run --insecure` (no
    authentication there)."""
    connect: list[str] = field(default_factory=list)
    """Endpoints of other hosts' supervisors to join (`tls/...` with `tls` set)."""
    tls: TLSSpec | None = None
    """Mutual TLS for this host's `tls/` endpoints."""


@dataclass(frozen=True)
class ClockSpec:
    mode: Literal["wall", "lockstep"] = "wall"
    """wall: every node on the wall clock (hardware, and the twin in real time). lockstep: simulated time
    from the supervisor, advanced one step once every node that had work in a step has done it, so load
    cannot change what happens (deploy/lockstep.py; one host only)."""
    step_hz: float = 120.0
    """lockstep: steps per simulated second; a node's rate_hz is rounded to a whole number of steps."""


@dataclass(frozen=True)
class GraphConfig:
    name: str
    nodes: dict[str, NodeSpec]
    robot: str = ""
    """The arm (configs/robots/<robot>.yaml), set once for the graph: every node whose params have a `robot`
    field gets it (empty: each node's own). `deploy run --robot` sets this."""
    hand: str = ""
    """The hand, likewise (`--hand`)."""
    hosts: dict[str, HostSpec] = field(default_factory=lambda: {"local": HostSpec()})
    heartbeat_period_s: float = 0.1
    heartbeat_timeout_s: float = 2.0
    """A node silent this long is lost (longer than its slowest callback)."""
    startup_timeout_s: float = 30.0
    shutdown_timeout_s: float = 3.0
    """SIGTERM -> SIGKILL grace per process."""
    safe_stop_grace_s: float = 0.5
    """After a safe stop, time for drivers to hold and disable before the graph is taken down."""
    external_topics: dict[str, str] = field(default_factory=dict)
    """topic -> message type for topics fed from outside the graph (e.g. a replay)."""
    clock: ClockSpec = field(default_factory=ClockSpec)

    @property
    def lockstep(self) -> bool:
        return self.clock.mode == "lockstep"

    def node_params(self, node: str, cls: type) -> dict[str, Any]:
        """The params `node` (of node class `cls`) is built with: its own, plus the graph's robot and hand
        where its Params have those fields."""
        params = dict(self.nodes[node].params)
        names = {f.name for f in dataclasses.fields(cls.Params)} if dataclasses.is_dataclass(cls.Params) else set()
        for key in ("robot", "hand"):
            if getattr(self, key) and key in names:
                params[key] = getattr(self, key)
        return params

    def heartbeat_timeout(self, node: str) -> float:
        return self.nodes[node].heartbeat_timeout_s or self.heartbeat_timeout_s

    def process_of(self, node: str) -> str:
        return self.nodes[node].process or node

    def processes(self, host: str | None = None) -> dict[str, list[str]]:
        """process group -> its nodes, in declaration order."""
        groups: dict[str, list[str]] = {}
        for name, spec in self.nodes.items():
            if host is None or spec.host == host:
                groups.setdefault(self.process_of(name), []).append(name)
        return groups

    def process_env(self, process: str) -> dict[str, str]:
        """The environment variables a process group's nodes set."""
        return {k: v for name, spec in self.nodes.items() if self.process_of(name) == process for k, v in spec.env.items()}

    def peer_publish_denials(self, host: str) -> dict[str, list[str]]:
        """For `host`'s router: each other TLS host (by its certificate's common name, which is its name in the
        graph) -> the graph's topics it may not publish: every node topic but its own nodes' (the system topics
        - heartbeats, status, safe stops - stay open to every host)."""
        system = {HEARTBEAT_TOPIC, STATUS_TOPIC, SAFE_STOP_TOPIC, CLOCK_TOPIC, STEP_DONE_TOPIC}
        topics = {t for spec in self.nodes.values() for t in spec.publishes.values()} - system
        return {peer: sorted(topics - {t for spec in self.nodes.values() if spec.host == peer for t in spec.publishes.values()})
                for peer, spec in self.hosts.items() if peer != host and spec.tls is not None}

    def topic_types(self) -> dict[str, str]:
        """topic -> message type name, for every topic in the graph (system topics included)."""
        types = {HEARTBEAT_TOPIC: "Heartbeat", STATUS_TOPIC: "Status", SAFE_STOP_TOPIC: "SafeStop",
                 **({CLOCK_TOPIC: "ClockTick"} if self.lockstep else {}), **self.external_topics}
        for name, spec in self.nodes.items():
            outputs = node_class(spec.cls).outputs
            for port, topic in spec.publishes.items():
                types[topic] = outputs[port].__name__
        return types

    def publishers(self) -> dict[str, str]:
        """topic -> publishing node."""
        return {topic: name for name, spec in self.nodes.items() for topic in spec.publishes.values()}

    def subscribers(self, topic: str) -> list[str]:
        return [n for n, s in self.nodes.items() if any(sub.topic == topic for sub in s.subscribes.values())]

    def without(self, nodes: set[str]) -> GraphConfig:
        return replace(self, nodes={n: s for n, s in self.nodes.items() if n not in nodes})


DRY_RUN_PREFIX = "/dry_run"


def dry_run(graph: GraphConfig) -> GraphConfig:
    """The graph with every joint command cut off from its drivers: each topic of JointTargets is published
    under /dry_run instead and its subscribers (the arm and hand drivers, or the twin) lose the subscription.
    Cameras, perception, the model and the planner run; the drivers connect and report, and move nothing;
    the log holds the commands that would have been sent."""
    targets = {topic for spec in graph.nodes.values() for port, topic in spec.publishes.items()
               if node_class(spec.cls).outputs[port].__name__ == "JointTargets"}
    nodes = {}
    for name, spec in graph.nodes.items():
        publishes = {p: DRY_RUN_PREFIX + t if t in targets else t for p, t in spec.publishes.items()}
        subscribes = {p: s for p, s in spec.subscribes.items() if s.topic not in targets}
        nodes[name] = replace(spec, publishes=publishes, subscribes=subscribes)
    return replace(graph, nodes=nodes)


BRINGUP_GRASP_CLASS = "planner.nodes.grasping.ScriptedGraspNode"


def bringup(graph: GraphConfig) -> GraphConfig:
    """The graph with every grasp generator (a node publishing GraspCandidates) replaced by the hand config's
    bring-up grasp in the tracked object's frame, on the same topic: the first supervised grasp on new
    hardware is one its operator can predict. Everything else (perception, the lift prediction, execution,
    the drivers) runs as the graph says."""
    nodes, replaced = {}, []
    for name, spec in graph.nodes.items():
        outputs = node_class(spec.cls).outputs
        grasps = [p for p in spec.publishes if outputs[p].__name__ == "GraspCandidates"]
        if grasps:
            spec = NodeSpec(BRINGUP_GRASP_CLASS, publishes={"grasps": spec.publishes[grasps[0]]}, rate_hz=1.0,
                            process=spec.process, host=spec.host)
            replaced.append(name)
        nodes[name] = spec
    if not replaced:
        raise ValueError(f"graph {graph.name}: no node publishes grasp candidates, so there is no grasp model "
                         "for --bringup to replace")
    return replace(graph, nodes=nodes)


def graph_to_json(graph: GraphConfig) -> str:
    return json.dumps(dataclasses.asdict(graph), indent=1)


def node_class(path: str) -> type:
    from core.node import Node

    module, _, name = path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ImportError(f"node class {path!r} not found: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise TypeError(f"{path} is not a core.node.Node")
    return cls


def _normalise(data: Any, source: str | Path) -> Any:
    """Accept `port: /topic` as shorthand for `port: {topic: /topic}`."""
    data = copy.deepcopy(data)
    if isinstance(data, dict) and isinstance(data.get("nodes"), dict):
        for name, spec in data["nodes"].items():
            if isinstance(spec, dict) and isinstance(spec.get("subscribes"), dict):
                spec["subscribes"] = {p: {"topic": s} if isinstance(s, str) else s for p, s in spec["subscribes"].items()}
            if isinstance(spec, dict) and "class" in spec:
                spec["cls"] = spec.pop("class")
    return data


def parse_graph(data: Any, source: str | Path = "<graph>") -> GraphConfig:
    """The graph's structure, checked field by field, without importing its node classes (`validate` does)."""
    return from_dict(GraphConfig, _normalise(data, source), source)


def graph_from_dict(data: Any, source: str | Path = "<graph>") -> GraphConfig:
    graph = parse_graph(data, source)
    validate(graph, source)
    return graph


def load_graph(path: Path) -> GraphConfig:
    return graph_from_dict(load_yaml(Path(path)), path)


def validate(graph: GraphConfig, source: str | Path) -> None:
    from deploy.codec import MESSAGE_TYPES

    if not graph.nodes:
        raise ConfigError(source, "nodes", "a graph needs at least one node")
    for key in ("heartbeat_period_s", "heartbeat_timeout_s", "startup_timeout_s", "shutdown_timeout_s"):
        value = getattr(graph, key)
        if not (math.isfinite(value) and value > 0):  # a zero period spins, a NaN timeout never fires
            raise ConfigError(source, key, f"must be a positive number of seconds, got {value}")
    if graph.heartbeat_timeout_s <= graph.heartbeat_period_s:
        raise ConfigError(source, "heartbeat_timeout_s", f"{graph.heartbeat_timeout_s} s is not longer than the "
                          f"heartbeat period {graph.heartbeat_period_s} s: every node would be lost")
    for name, host in graph.hosts.items():
        uses_tls = [e for e in host.listen + host.connect if e.startswith("tls/")]
        if uses_tls and host.tls is None:
            raise ConfigError(source, f"hosts.{name}.tls", f"endpoints {uses_tls} need the host's certificates "
                              "(tls: {root_ca: ..., certificate: ..., private_key: ...})")
    if not (math.isfinite(graph.safe_stop_grace_s) and graph.safe_stop_grace_s >= 0):
        raise ConfigError(source, "safe_stop_grace_s", f"must be >= 0 s, got {graph.safe_stop_grace_s}")
    if graph.lockstep:
        if not graph.clock.step_hz > 0 or graph.clock.step_hz == float("inf"):
            raise ConfigError(source, "clock.step_hz", f"must be a positive number, got {graph.clock.step_hz}")
        if len({s.host for s in graph.nodes.values()}) > 1:
            raise ConfigError(source, "clock.mode", "lockstep runs on one host; this graph spans "
                              f"{sorted({s.host for s in graph.nodes.values()})}")
    for topic, type_name in graph.external_topics.items():
        if type_name not in MESSAGE_TYPES:
            raise ConfigError(source, f"external_topics.{topic}", f"unknown message type {type_name!r}")
    published: dict[str, tuple[str, type]] = {}
    for name, spec in graph.nodes.items():
        where = f"nodes.{name}"
        try:
            cls = node_class(spec.cls)
        except (ImportError, TypeError) as exc:
            raise ConfigError(source, f"{where}.class", str(exc)) from None
        if spec.host not in graph.hosts:
            raise ConfigError(source, f"{where}.host", f"unknown host {spec.host!r} (hosts: {sorted(graph.hosts)})")
        if not (math.isfinite(spec.rate_hz) and spec.rate_hz >= 0):
            raise ConfigError(source, f"{where}.rate_hz", f"must be a finite number >= 0, got {spec.rate_hz}")
        if not (math.isfinite(spec.heartbeat_timeout_s) and spec.heartbeat_timeout_s >= 0):
            raise ConfigError(source, f"{where}.heartbeat_timeout_s", f"must be >= 0 s (0: the graph's), got "
                              f"{spec.heartbeat_timeout_s}")
        if graph.lockstep and spec.rate_hz > graph.clock.step_hz:
            raise ConfigError(source, f"{where}.rate_hz", f"{spec.rate_hz} Hz is faster than the lockstep clock's "
                              f"{graph.clock.step_hz} steps/s")
        if not 0 <= spec.realtime_priority <= 98:
            raise ConfigError(source, f"{where}.realtime_priority", f"must be 0 (off) or 1-98, got {spec.realtime_priority}")
        if any(c < 0 for c in spec.cpus):
            raise ConfigError(source, f"{where}.cpus", f"CPU indices are >= 0, got {spec.cpus}")
        for port, topic in spec.publishes.items():
            if port not in cls.outputs:
                raise ConfigError(source, f"{where}.publishes.{port}", f"{spec.cls} has no output {port!r} (outputs: {sorted(cls.outputs)})")
            if not topic.startswith("/") or topic.startswith(SYSTEM_PREFIX):
                raise ConfigError(source, f"{where}.publishes.{port}", f"topics start with '/' and not {SYSTEM_PREFIX}, got {topic!r}")
            if topic in published or topic in graph.external_topics:
                other = published[topic][0] if topic in published else "external_topics"
                raise ConfigError(source, f"{where}.publishes.{port}", f"topic {topic} already published by {other}")
            published[topic] = (name, cls.outputs[port])
        for port, sub in spec.subscribes.items():
            if port not in cls.inputs:
                raise ConfigError(source, f"{where}.subscribes.{port}", f"{spec.cls} has no input {port!r} (inputs: {sorted(cls.inputs)})")
            if sub.depth < 1:
                raise ConfigError(source, f"{where}.subscribes.{port}.depth", "must be >= 1")
        for key in ("robot", "hand"):
            if getattr(graph, key) and key in spec.params:
                raise ConfigError(source, f"{where}.params.{key}", f"the graph sets {key}: {getattr(graph, key)} once "
                                  f"for every node; drop it here")
        params = cls.make_params(graph.node_params(name, cls), source, f"{where}.params")
        for port, why in cls.needed_inputs(params).items():
            if port not in spec.subscribes:
                raise ConfigError(source, f"{where}.subscribes", f"{why}: subscribe its {port!r} input")
    env_of: dict[str, dict[str, tuple[str, str]]] = {}  # process -> variable -> (value, node)
    for name, spec in graph.nodes.items():
        for key, value in spec.env.items():
            seen = env_of.setdefault(graph.process_of(name), {})
            if key in seen and seen[key][0] != value:
                raise ConfigError(source, f"nodes.{name}.env.{key}", f"{value!r} conflicts with {seen[key][0]!r} from "
                                  f"node {seen[key][1]} in the same process {graph.process_of(name)!r}")
            seen[key] = (value, name)
    system = {HEARTBEAT_TOPIC: "Heartbeat", STATUS_TOPIC: "Status", SAFE_STOP_TOPIC: "SafeStop"}
    for name, spec in graph.nodes.items():
        cls = node_class(spec.cls)
        for port, sub in spec.subscribes.items():
            where = f"nodes.{name}.subscribes.{port}"
            if sub.topic in published:
                have = published[sub.topic][1].__name__
            elif sub.topic in graph.external_topics:
                have = graph.external_topics[sub.topic]
            elif sub.topic in system:
                have = system[sub.topic]
            else:
                raise ConfigError(source, where, f"no node publishes {sub.topic} (published: {sorted(published)})")
            want = cls.inputs[port].__name__
            if have != want:
                raise ConfigError(source, where, f"{sub.topic} carries {have}, port {port!r} takes {want}")
