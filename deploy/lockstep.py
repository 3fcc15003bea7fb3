"""Simulated time for a whole graph, in lockstep: ROS's /clock with
use_sim_time, made deterministic.

The supervisor owns the clock (`LockstepMaster`). Step k, at simulated time
k / step_hz:

1. It publishes a ClockTick naming the nodes that act in this step (new
   inputs, a tick due, or the first step) and, for each of their gated ports,
   how many messages that port must have received in all by now.
2. Each acting node waits until those messages are in (`StepGate`),
   dispatches them port by port in the order its graph entry lists its
   subscriptions (a latest-only port delivers only the newest of the step),
   ticks if due, and answers with a StepDone: how many messages it has
   published in all, per topic.
3. Once every acting node has answered, what was published in step k is the
   input of step k+1.

So a node sees exactly the messages of the step before, in a fixed order,
however loaded the machine is: the same inputs give the same run. A message
takes one step per hop. Simulated time stands still while a node computes (a
grasp model sampling for seconds costs no simulated time); a node that must
keep to a compute budget in simulated time says so in its own params.

Gated ports are those fed by a participant (a node that publishes, subscribes
or ticks); system topics, external topics and raw taps (the recorder) are
delivered as they arrive, as in wall-clock mode.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from core.messages import ClockTick, StepDone
from deploy.codec import codec_for
from deploy.graph import CLOCK_TOPIC, STEP_DONE_TOPIC, GraphConfig
from deploy.transport import Bus


def participants(graph: GraphConfig) -> list[str]:
    """The nodes that take part in the steps."""
    return [n for n, s in graph.nodes.items() if s.publishes or s.subscribes or s.rate_hz > 0]


def gated_ports(graph: GraphConfig, node: str) -> dict[str, str]:
    """port -> topic of `node`'s inputs whose messages are counted into steps, in the graph's order."""
    publishers = graph.publishers()
    members = set(participants(graph))
    return {port: sub.topic for port, sub in graph.nodes[node].subscribes.items()
            if publishers.get(sub.topic) in members}


def ticks_every(graph: GraphConfig, node: str) -> int:
    """Steps between `node`'s ticks (0: it does not tick)."""
    rate = graph.nodes[node].rate_hz
    return max(1, round(graph.clock.step_hz / rate)) if rate > 0 else 0


class LockstepMaster:
    """The supervisor's side: advances the steps and waits for the acting nodes' answers."""

    def __init__(self, graph: GraphConfig, bus: Bus):
        self.graph = graph
        self.step_ns = round(1e9 / graph.clock.step_hz)
        self.nodes = participants(graph)
        self.ports = {n: gated_ports(graph, n) for n in self.nodes}
        self.every = {n: ticks_every(graph, n) for n in self.nodes}
        self.published: dict[str, int] = {}
        self.delivered: dict[str, int] = {f"{n}:{p}": 0 for n, ports in self.ports.items() for p in ports}
        self.step = 0
        self._answers: dict[str, StepDone] = {}
        self._answered = threading.Condition()
        self._clock = bus.publisher(CLOCK_TOPIC)
        done = codec_for(StepDone)
        bus.subscribe(STEP_DONE_TOPIC, lambda env: self._on_done(done.decode(env.payload)))

    @property
    def sim_ns(self) -> int:
        """Simulated time of the step in progress (or the next one)."""
        return self.step * self.step_ns

    def _on_done(self, done: StepDone) -> None:
        with self._answered:
            if done.step == self.step:
                self._answers[done.node] = done
                self._answered.notify_all()

    def next_tick(self) -> ClockTick:
        """What step `self.step` asks of whom."""
        expected = {f"{n}:{p}": self.published.get(t, 0) for n, ports in self.ports.items() for p, t in ports.items()}
        ticking = tuple(n for n in self.nodes if self.every[n] and self.step % self.every[n] == 0)
        acting = tuple(n for n in self.nodes if self.step == 0 or n in ticking
                       or any(expected[f"{n}:{p}"] > self.delivered[f"{n}:{p}"] for p in self.ports[n]))
        mine = {k: v for k, v in expected.items() if k.split(":", 1)[0] in acting}
        return ClockTick(self.sim_ns, self.step, acting, ticking, mine)

    def run(self, halt: threading.Event, until_ns: int | None = None) -> None:
        """Step until `halt` is set or simulated time reaches `until_ns`."""
        codec = codec_for(ClockTick)
        while not halt.is_set() and (until_ns is None or self.sim_ns < until_ns):
            tick = self.next_tick()
            if tick.acting:
                with self._answered:
                    self._answers.clear()
                self._clock.put(codec.encode(tick))
                with self._answered:
                    while not halt.is_set() and set(self._answers) < set(tick.acting):
                        self._answered.wait(0.1)
                    if halt.is_set():
                        return
                    for done in self._answers.values():
                        self.published.update(done.published)
                self.delivered.update(tick.expected)
            with self._answered:
                self.step += 1


@dataclass
class _Port:
    policy: str
    depth: int
    arrived: deque
    taken: int = 0
    """Messages of this port already handed out (dispatched or dropped)."""


class StepGate:
    """A node's side: its gated inputs wait here until a ClockTick says how many belong to the step."""

    def __init__(self, policies: dict[str, tuple[str, int]], on_arrival):
        """policies: gated port -> ("latest" | "fifo", depth), in dispatch order; on_arrival() wakes the runner."""
        self._ports = {p: _Port(policy, depth, deque()) for p, (policy, depth) in policies.items()}
        self._lock = threading.Lock()
        self._on_arrival = on_arrival
        self.drops: dict[str, int] = {p: 0 for p in policies}

    def __contains__(self, port: str) -> bool:
        return port in self._ports

    def put(self, port: str, item: Any) -> None:
        with self._lock:
            self._ports[port].arrived.append(item)
        self._on_arrival()

    def ready(self, expected: dict[str, int]) -> bool:
        """Every port has received its expected total."""
        with self._lock:
            return all(q.taken + len(q.arrived) >= expected.get(p, 0) for p, q in self._ports.items())

    def take(self, expected: dict[str, int]) -> Iterator[tuple[str, Any]]:
        """The step's messages, port by port; later arrivals stay for the next step."""
        batch = []
        with self._lock:
            for port, q in self._ports.items():
                n = max(0, expected.get(port, 0) - q.taken)
                items = [q.arrived.popleft() for _ in range(n)]
                q.taken += n
                keep = 1 if q.policy == "latest" else q.depth
                self.drops[port] += max(0, len(items) - keep)
                batch += [(port, item) for item in items[-keep:]] if items else []
        return iter(batch)
