"""Runs one node on a bus: its thread, input queues, tick timer, heartbeats.

Start-up barrier: a node starts (opens devices, loads models), declares its
subscriptions and beats; it delivers messages and ticks only once its
supervisor beats back, i.e. once every node of the graph is up - so no early
message is lost to a subscriber that is not there yet. If the supervisor goes
silent, the node stops itself (safe stop first): no orphans drive a robot.

In a lockstep graph (deploy/lockstep.py) the node's clock is the
supervisor's simulated time: its gated inputs are dispatched and its ticks
run step by step, and `now_ns` is the step's time.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import traceback
from typing import Any

from core.messages import ClockTick, Heartbeat, Level, SafeStop, Status, StepDone
from core.node import Node, RawMessage
from deploy.codec import DecodeError, codec_for
from deploy.graph import (
    CLOCK_TOPIC, HEARTBEAT_TOPIC, SAFE_STOP_TOPIC, STATUS_TOPIC, STEP_DONE_TOPIC, GraphConfig, node_class,
)
from deploy.inbox import Inbox
from deploy.lockstep import StepGate, gated_ports, participants
from deploy.transport import Bus, Envelope

log = logging.getLogger(__name__)

SUPERVISOR_PREFIX = "_supervisor"
_SAFE_STOP_PORT, _RAW_PORT, _CLOCK_PORT = "__safe_stop", "__raw", "__clock"


class NodeRunner:
    def __init__(self, name: str, graph: GraphConfig, bus: Bus, host: str = "local"):
        self.name, self.graph, self.bus, self.host = name, graph, bus, host
        self.spec = graph.nodes[name]
        self.cls: type[Node] = node_class(self.spec.cls)
        self.node: Node = self.cls(self.cls.make_params(graph.node_params(name, self.cls), f"node {name}"), self)
        self._publishers = {port: (bus.publisher(topic), codec_for(self.cls.outputs[port]))
                            for port, topic in self.spec.publishes.items()}
        self._raw_publishers = {topic: bus.publisher(topic) for topic in self.node.raw_outputs()}
        self._beat = bus.publisher(HEARTBEAT_TOPIC)
        self._status = bus.publisher(STATUS_TOPIC)
        policies = {port: (sub.queue, sub.depth) for port, sub in self.spec.subscribes.items()}
        policies.update({_SAFE_STOP_PORT: ("fifo", 10), _RAW_PORT: ("fifo", 100_000), _CLOCK_PORT: ("fifo", 100)})
        self.inbox = Inbox(policies)
        self.gate: StepGate | None = None
        if graph.lockstep and name in participants(graph):
            self.gate = StepGate({p: policies[p] for p in gated_ports(graph, name)}, self.inbox.wake)
            self._step_done = bus.publisher(STEP_DONE_TOPIC)
        self._sim_ns = 0
        self._published: dict[str, int] = {}
        """topic -> messages published on it (lockstep answers carry it)."""
        self._publish_lock = threading.Lock()
        self._stop = threading.Event()
        self._released = threading.Event()  # the supervisor is beating
        self._last_supervisor_beat = 0.0
        self._sequence = 0
        self.failed: str | None = None
        self.decode_errors: dict[str, int] = {}
        self.thread = threading.Thread(target=self._run, name=f"node:{name}", daemon=True)

    # --- NodeIO ---
    def publish(self, port: str, message: Any) -> None:
        if port not in self.cls.outputs:
            raise KeyError(f"{self.name}: no output port {port!r}")
        if port in self._publishers:  # an output nobody wired is not an error
            publisher, codec = self._publishers[port]
            self._put(publisher, self.spec.publishes[port], codec.encode(message))

    def publish_raw(self, topic: str, payload: bytes) -> None:
        if topic not in self._raw_publishers:
            raise KeyError(f"{self.name}: {topic} is not among its raw outputs")
        self._put(self._raw_publishers[topic], topic, payload)

    def _put(self, publisher, topic: str, payload: bytes) -> None:
        with self._publish_lock:
            publisher.put(payload)
            self._published[topic] = self._published.get(topic, 0) + 1

    def now_ns(self) -> int:
        return self._sim_ns if self.graph.lockstep else time.time_ns()

    def report(self, level: int, event: str, message: str) -> None:
        self._status.put(codec_for(Status).encode(Status(self.now_ns(), self.name, level, event, message)))

    # --- lifecycle ---
    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.inbox.wake()

    def join(self, timeout: float | None = None) -> None:
        self.thread.join(timeout)

    def _subscribe(self) -> None:
        for port, sub in self.spec.subscribes.items():
            queue = self.gate if self.gate is not None and port in self.gate else self.inbox
            self.bus.subscribe(sub.topic, lambda env, port=port, queue=queue: queue.put(port, env))
        self.bus.subscribe(SAFE_STOP_TOPIC, lambda env: self.inbox.put(_SAFE_STOP_PORT, env))
        if self.graph.lockstep:
            self.bus.subscribe(CLOCK_TOPIC, lambda env: self.inbox.put(_CLOCK_PORT, env))
        beat = codec_for(Heartbeat)

        def on_beat(env: Envelope) -> None:
            if beat.decode(env.payload).node == f"{SUPERVISOR_PREFIX}:{self.host}":
                self._last_supervisor_beat = time.monotonic()
                self._released.set()

        self.bus.subscribe(HEARTBEAT_TOPIC, on_beat)
        for pattern in self.node.raw_topics():
            self.bus.subscribe(pattern, lambda env: self.inbox.put(
                _RAW_PORT, RawMessage(env.topic, env.payload, env.publish_ns, env.sequence, time.time_ns())))

    def _heartbeat(self) -> None:
        self._sequence += 1
        drops = {p: n for p, n in self.inbox.drops.items() if not p.startswith("__")}
        if self.gate is not None:
            drops.update({p: drops.get(p, 0) + n for p, n in self.gate.drops.items()})
        self._beat.put(codec_for(Heartbeat).encode(Heartbeat(time.time_ns(), self.name, os.getpid(), self._sequence, drops)))

    def _dispatch(self, port: str, item: Any) -> None:
        if port == _RAW_PORT:
            self.node.on_raw(item)
        elif port == _SAFE_STOP_PORT:
            self.node.on_safe_stop(codec_for(SafeStop).decode(item.payload).reason)
        else:
            try:
                message = codec_for(self.cls.inputs[port]).decode(item.payload)
            except DecodeError as exc:  # a bad message is dropped and reported; it never kills the node
                self.decode_errors[port] = self.decode_errors.get(port, 0) + 1
                self.report(Level.WARNING, "decode_error", f"{port} ({item.topic}): {exc}")
                return
            self.node.on_message(port, message)

    def _run(self) -> None:
        try:
            self._apply_scheduling()
            self.node.start()
            self._subscribe()
            self._loop()
        except Exception as exc:  # reported, then the supervisor takes the graph to a safe stop
            self.failed = f"{type(exc).__name__}: {exc}"
            log.error("node %s failed:\n%s", self.name, traceback.format_exc())
            try:
                self.report(Level.ERROR, "node_failed", self.failed)
            except Exception:
                log.exception("node %s: could not report its failure", self.name)
        finally:
            self._drain_raw()
            try:
                self.node.close()
            except Exception:
                log.exception("node %s: close() failed", self.name)

    def _drain_raw(self) -> None:
        """Raw subscriptions (the recorder) get what is still queued before the node closes: a graph that fails
        at start-up is never released, and its log must still hold the failure's status events."""
        while (item := self.inbox.get(0.0)) is not None:
            if item[0] == _RAW_PORT:
                try:
                    self.node.on_raw(item[1])
                except Exception:
                    log.exception("node %s: on_raw while closing failed", self.name)
                    return

    def _apply_scheduling(self) -> None:
        """Priority and affinity of this node's thread (Linux applies both per thread)."""
        spec = self.spec
        try:
            if spec.cpus:
                os.sched_setaffinity(0, spec.cpus)
            if spec.realtime_priority:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(spec.realtime_priority))
        except (OSError, AttributeError) as exc:  # a lab PC without rtprio still runs, slower to wake
            self.report(Level.WARNING, "scheduling", f"could not set priority {spec.realtime_priority} / "
                        f"cpus {spec.cpus}: {exc}; running with normal scheduling")

    def _loop(self) -> None:
        beat_period = self.graph.heartbeat_period_s
        while not self._released.is_set():  # start-up barrier: beat until the supervisor answers
            if self._stop.is_set():
                return
            self._heartbeat()
            self._released.wait(beat_period)
        tick_period = 1.0 / self.spec.rate_hz if self.spec.rate_hz > 0 and not self.graph.lockstep else None
        step: ClockTick | None = None  # lockstep: the step this node acts in, until its inputs are in
        next_beat = next_tick = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                self._heartbeat()
                next_beat = now + beat_period
                if now - self._last_supervisor_beat > self.graph.heartbeat_timeout_s:
                    self.node.on_safe_stop("supervisor lost")
                    raise RuntimeError("supervisor heartbeat lost; stopped")
            if tick_period is not None and now >= next_tick:
                self.node.tick(time.time_ns())
                next_tick += tick_period
                if next_tick <= time.monotonic():  # overran: skip the missed ticks rather than burst to catch up
                    next_tick = time.monotonic() + tick_period
            if step is not None and self.gate.ready(self._expected(step)):
                self._step(step)
                step = None
                continue
            deadline = min(next_beat, next_tick) if tick_period is not None else next_beat
            while (item := self.inbox.get(max(0.0, deadline - time.monotonic()))) is not None:
                if item[0] == _CLOCK_PORT:
                    clock = codec_for(ClockTick).decode(item[1].payload)
                    self._sim_ns = clock.stamp_ns
                    if self.gate is not None and self.name in clock.acting:
                        step = clock
                        break
                    continue
                self._dispatch(*item)
                if self._stop.is_set() or time.monotonic() >= deadline:
                    break

    def _expected(self, clock: ClockTick) -> dict[str, int]:
        prefix = f"{self.name}:"
        return {k[len(prefix):]: v for k, v in clock.expected.items() if k.startswith(prefix)}

    def _step(self, clock: ClockTick) -> None:
        """One lockstep step: the step's inputs in port order, the tick if due, then the answer."""
        for port, envelope in self.gate.take(self._expected(clock)):
            self._dispatch(port, envelope)
        if self.name in clock.ticking:
            self.node.tick(clock.stamp_ns)
        with self._publish_lock:
            published = dict(self._published)
        self._step_done.put(codec_for(StepDone).encode(StepDone(clock.stamp_ns, self.name, clock.step, published)))
