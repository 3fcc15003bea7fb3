"""Launching and supervising a graph.

`ProcessLauncher` runs each process group of this host as its own OS process
(python -m deploy.node_process), its supervisor being this host's Zenoh router;
`ThreadLauncher` runs every node as a thread on an in-process bus (unit tests).
Both use the same `Supervisor`: it releases the nodes once all of the graph's
nodes, on every host, have beaten,
watches heartbeats, exits and node failures, and on any of them publishes a
status event and a safe stop (drivers hold, then disable) before taking the
graph down. Shutdown is bounded: SIGTERM, then SIGKILL after the grace time,
in reverse start order, and every process is reaped. In a lockstep graph the
supervisor also owns the simulated clock (deploy/lockstep.py), and a run's
duration is simulated time.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

from core.messages import Heartbeat, Level, SafeStop, Status
from core.node import END_OF_INPUT
from deploy.codec import codec_for
from deploy.graph import HEARTBEAT_TOPIC, SAFE_STOP_TOPIC, STATUS_TOPIC, GraphConfig, graph_to_json
from deploy.lockstep import LockstepMaster
from deploy.runner import SUPERVISOR_PREFIX, NodeRunner
from deploy.transport import Bus, BusError, LocalBus, ZenohBus, off_loopback, resolve_endpoint

log = logging.getLogger(__name__)


@dataclass
class GraphResult:
    reason: str
    """"requested" (signal, duration, stop()), or what failed: node_died, heartbeat_lost, node_failed, startup_timeout."""
    events: list[Status] = field(default_factory=list)
    signal: int | None = None
    """The signal (SIGINT, SIGTERM) that asked for the stop, if one did: a caller that runs graph after graph
    (a benchmark) stops too, rather than count the cut-short run."""

    @property
    def ok(self) -> bool:
        return self.reason == "requested"


class Worker(Protocol):
    name: str
    nodes: list[str]

    def alive(self) -> bool: ...

    def terminate(self) -> None: ...

    def kill(self) -> None: ...

    def wait(self, timeout: float) -> bool:
        """True once it has ended."""
        ...


def start_order(graph: GraphConfig, groups: dict[str, list[str]]) -> list[str]:
    """Process groups with publishers before their subscribers (declaration order breaks ties and cycles)."""
    publishers = graph.publishers()
    needs = {g: set() for g in groups}
    for group, nodes in groups.items():
        for node in nodes:
            for sub in graph.nodes[node].subscribes.values():
                source = publishers.get(sub.topic)
                if source is not None and graph.process_of(source) in groups and graph.process_of(source) != group:
                    needs[group].add(graph.process_of(source))
    order: list[str] = []
    while len(order) < len(groups):
        ready = [g for g in groups if g not in order and needs[g] <= set(order)]
        order.append(ready[0] if ready else next(g for g in groups if g not in order))
    return order


ESTOP_ACK = "estop_received"
"""The supervisor's status event for an e-stop it received; its message starts with the stop's stamp."""


class Supervisor:
    def __init__(self, graph: GraphConfig, bus: Bus, host: str = "local",
                 stop_on: Callable[[Status], bool] | None = None):
        """`stop_on`: a status event after which the run has done its job and stops cleanly (e.g. a dry run's
        first attempt)."""
        self.graph, self.bus, self.host, self.stop_on = graph, bus, host, stop_on
        self.nodes = [n for n, s in graph.nodes.items() if s.host == host]
        self.last_beat: dict[str, float] = {}
        self.failures: list[Status] = []
        self.events: list[Status] = []
        self._lock = threading.Lock()
        self._stop_requested = threading.Event()
        self._beat = bus.publisher(HEARTBEAT_TOPIC)
        self._status = bus.publisher(STATUS_TOPIC)
        self._safe_stop = bus.publisher(SAFE_STOP_TOPIC)
        self._sequence = 0
        self._beating_done = threading.Event()
        self._beater = threading.Thread(target=self._beat_loop, name="supervisor-heartbeat", daemon=True)
        beat, status = codec_for(Heartbeat), codec_for(Status)
        bus.subscribe(HEARTBEAT_TOPIC, lambda env: self._on_beat(beat.decode(env.payload)))
        bus.subscribe(STATUS_TOPIC, lambda env: self._on_status(status.decode(env.payload)))
        safe_stop = codec_for(SafeStop)
        bus.subscribe(SAFE_STOP_TOPIC, lambda env: self._on_safe_stop(safe_stop.decode(env.payload)))
        self._stopping = False
        self.clock = LockstepMaster(graph, bus) if graph.lockstep else None
        self._halt_clock = threading.Event()

    def now_ns(self) -> int:
        """The graph's time: simulated in lockstep, else Unix time."""
        return self.clock.sim_ns if self.clock is not None else time.time_ns()

    def _on_beat(self, beat: Heartbeat) -> None:
        if beat.node in self.graph.nodes:
            with self._lock:
                self.last_beat[beat.node] = time.monotonic()

    def _on_status(self, status: Status) -> None:
        with self._lock:
            self.events.append(status)
            if status.event == "node_failed" and status.node in self.nodes:
                self.failures.append(("node_failed", status.node, status.message))
            if status.event == END_OF_INPUT:  # a finite source (a replay) is done
                self._stop_requested.set()
            if self.stop_on is not None and self.stop_on(status):
                self._stop_requested.set()

    def _on_safe_stop(self, stop: SafeStop) -> None:
        """A safe stop not of our making is an e-stop (`deploy estop`, a button node, another host); it is
        acknowledged on /status (`deploy estop` waits for that, so a stop that reached no supervisor is
        reported as such)."""
        with self._lock:
            if self._stopping:
                return
            self.failures.append(("estop", "estop", stop.reason))
        self._publish_status(Level.ERROR, ESTOP_ACK, f"{SUPERVISOR_PREFIX}:{self.host}", f"{stop.stamp_ns} {stop.reason}")

    def request_stop(self) -> None:
        self._stop_requested.set()

    def _publish_status(self, level: int, event: str, node: str, message: str) -> Status:
        status = Status(self.now_ns(), node, level, event, message)
        self._status.put(codec_for(Status).encode(status))
        log.log(logging.ERROR if level >= Level.ERROR else logging.INFO, "%s %s: %s", event, node, message)
        return status

    def _beat_loop(self) -> None:
        """Beats from release until the last node is down: nodes shut down in turn must not
        take a slow shutdown for a lost supervisor."""
        while not self._beating_done.is_set():
            self._sequence += 1
            self._beat.put(codec_for(Heartbeat).encode(
                Heartbeat(time.time_ns(), f"{SUPERVISOR_PREFIX}:{self.host}", os.getpid(), self._sequence)))
            self._beating_done.wait(self.graph.heartbeat_period_s)

    def _failure(self, workers: list[Worker]) -> tuple[str, str, str] | None:
        """(event, node, message) for the first failure seen, else None."""
        with self._lock:
            if self.failures:
                return self.failures[0]
            beats = dict(self.last_beat)
        for w in workers:
            if not w.alive():
                return "node_died", ",".join(w.nodes), f"process {w.name} exited"
        now = time.monotonic()
        for node in self.nodes:
            if now - beats.get(node, now) > self.graph.heartbeat_timeout(node):
                return "heartbeat_lost", node, f"no heartbeat for {now - beats[node]:.1f} s"
        return None

    def supervise(self, workers: list[Worker], duration_s: float | None = None) -> GraphResult:
        period = self.graph.heartbeat_period_s
        deadline = time.monotonic() + self.graph.startup_timeout_s
        failure = None
        # start-up: wait for the first beat of every node of the graph, this host's and the others': a node
        # released while a subscriber on another host is still loading would publish into the void
        while failure is None and not self._stop_requested.is_set():
            with self._lock:
                missing = [n for n in self.graph.nodes if n not in self.last_beat]
            if not missing:
                break
            failure = self._failure(workers)
            if failure is None and time.monotonic() > deadline:
                failure = ("startup_timeout", ",".join(missing), f"not up after {self.graph.startup_timeout_s} s")
            time.sleep(period / 2)
        end = None if duration_s is None or self.clock is not None else time.monotonic() + duration_s
        stepper = None
        if failure is None and not self._beater.is_alive():
            self._beater.start()  # releases the nodes
            if self.clock is not None:  # a lockstep run's duration is simulated time
                until = None if duration_s is None else round(duration_s * 1e9)
                stepper = threading.Thread(target=self.clock.run, args=(self._halt_clock, until),
                                           name="lockstep-clock", daemon=True)
                stepper.start()
        while failure is None and not self._stop_requested.is_set():
            failure = self._failure(workers)
            if (end is not None and time.monotonic() >= end) or (stepper is not None and not stepper.is_alive()):
                break
            self._stop_requested.wait(period)
        self._halt_clock.set()
        if failure is None:
            self.stop(workers)
            return GraphResult("requested", self.events)
        event, node, message = failure
        with self._lock:
            self._stopping = True  # our own safe stop below is not another e-stop
        self._await_listeners(workers, node.split(","))
        self._publish_status(Level.ERROR, event, node, message)
        self._publish_status(Level.ERROR, "safe_stop", f"{SUPERVISOR_PREFIX}:{self.host}", f"{event}: {node}")
        self._safe_stop.put(codec_for(SafeStop).encode(SafeStop(self.now_ns(), f"{event}: {node}: {message}")))
        time.sleep(self.graph.safe_stop_grace_s)  # drivers hold and disable; the beat thread keeps beating
        self.stop(workers)
        return GraphResult(event, self.events)

    def _await_listeners(self, workers: list[Worker], failed: list[str], limit_s: float = 5.0) -> None:
        """Before the failure is announced: every other node still starting has subscribed (its first beat comes
        after its subscriptions), so the recorder of a graph that fails at start-up logs why."""
        end = time.monotonic() + min(limit_s, self.graph.startup_timeout_s)
        alive = {n for w in workers if w.alive() for n in w.nodes} - set(failed)
        while time.monotonic() < end:
            with self._lock:
                if alive <= set(self.last_beat):
                    return
            time.sleep(0.05)

    def stop(self, workers: list[Worker]) -> None:
        for w in reversed(workers):
            w.terminate()
            if not w.wait(self.graph.shutdown_timeout_s):
                log.warning("%s did not stop within %.1f s; killing it", w.name, self.graph.shutdown_timeout_s)
                w.kill()
                w.wait(self.graph.shutdown_timeout_s)
        self._beating_done.set()


class ProcessWorker:
    def __init__(self, name: str, nodes: list[str], graph_file: Path, host: str, endpoint: str,
                 env: dict[str, str] | None = None):
        self.name, self.nodes = name, nodes
        cmd = [sys.executable, "-m", "deploy.node_process", "--graph", str(graph_file), "--process", name,
               "--host", host, "--connect", endpoint, "--parent", str(os.getpid())]
        # own session: a terminal's Ctrl-C reaches the supervisor only, which stops nodes in order
        self.popen = subprocess.Popen(cmd, start_new_session=True, env={**os.environ, **(env or {})})

    def alive(self) -> bool:
        return self.popen.poll() is None

    def terminate(self) -> None:
        if self.alive():
            self.popen.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        if self.alive():
            self.popen.kill()

    def wait(self, timeout: float) -> bool:
        try:
            self.popen.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False


class ThreadWorker:
    def __init__(self, name: str, runners: list[NodeRunner]):
        self.name, self.runners = name, runners
        self.nodes = [r.name for r in runners]
        for r in runners:
            r.start()

    def alive(self) -> bool:
        return all(r.thread.is_alive() for r in self.runners)

    def terminate(self) -> None:
        for r in self.runners:
            r.stop()

    def kill(self) -> None:
        """Threads cannot be killed; they are daemons and die with the process."""

    def wait(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        for r in self.runners:
            r.join(max(0.0, end - time.monotonic()))
        return not any(r.thread.is_alive() for r in self.runners)


class _SignalStop:
    """SIGINT/SIGTERM request a clean stop (main thread only)."""

    def __init__(self, supervisor: Supervisor):
        self.supervisor = supervisor
        self.previous = {}
        self.received: int | None = None

    def _stop(self, signum: int, _frame) -> None:
        self.received = signum
        self.supervisor.request_stop()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self._stop)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


class ProcessLauncher:
    """One OS process per process group of `host`; this process is the host's Zenoh router."""

    def __init__(self, graph: GraphConfig, host: str = "local", insecure: bool = False,
                 stop_on: Callable[[Status], bool] | None = None):
        """`insecure`: listen off loopback on endpoints that authenticate nobody (a trusted lab network);
        `tls/` endpoints of a host with `tls` need no such leave: mutual TLS lets in only the lab CA's hosts.
        `stop_on`: as Supervisor's."""
        if host not in graph.hosts:
            raise ValueError(f"host {host!r} not in the graph's hosts {sorted(graph.hosts)}")
        self.graph, self.host = graph, host
        spec = graph.hosts[host]
        exposed = [e for e in spec.listen if off_loopback(e) and not (e.startswith("tls/") and spec.tls is not None)]
        if exposed and not insecure:
            raise BusError(f"host {host!r} would listen on {', '.join(exposed)}, reachable from other machines, and "
                           "the bus authenticates nobody there (anyone could read it or publish commands); use a "
                           "private or loopback endpoint, or pass --insecure on a trusted, isolated network")
        listen = [resolve_endpoint(e, graph.name) for e in spec.listen]
        self.endpoint = listen[0]
        # a peer host publishes its own nodes' topics only: a lab machine of the CA cannot pose as another's node
        self.bus = ZenohBus(graph.name, "router", listen, spec.connect, spec.tls,
                            graph.peer_publish_denials(host) if spec.tls is not None else None)
        self.supervisor = Supervisor(graph, self.bus, host, stop_on)
        self.workers: list[ProcessWorker] = []

    def run(self, duration_s: float | None = None) -> GraphResult:
        groups = self.graph.processes(self.host)
        with tempfile.TemporaryDirectory(prefix="tro-graph-") as tmp, _SignalStop(self.supervisor) as signals:
            graph_file = Path(tmp) / "graph.json"
            graph_file.write_text(graph_to_json(self.graph))
            workers = self.workers
            try:
                for name in start_order(self.graph, groups):
                    workers.append(ProcessWorker(name, groups[name], graph_file, self.host, self.endpoint,
                                                 self.graph.process_env(name)))
                return replace(self.supervisor.supervise(workers, duration_s), signal=signals.received)
            finally:
                self.supervisor.stop(workers)  # also on an exception here: never leave children behind
                self.bus.close()

    def request_stop(self) -> None:
        self.supervisor.request_stop()


class ThreadLauncher:
    """Every node a thread on one in-process bus: the same runners and supervisor, for tests."""

    def __init__(self, graph: GraphConfig):
        self.graph = graph
        self.bus = LocalBus()
        self.supervisor = Supervisor(graph, self.bus)

    def run(self, duration_s: float | None = None) -> GraphResult:
        groups = self.graph.processes("local")
        workers: list[Worker] = []
        try:
            for name in start_order(self.graph, groups):
                workers.append(ThreadWorker(name, [NodeRunner(n, self.graph, self.bus) for n in groups[name]]))
            return self.supervisor.supervise(workers, duration_s)
        finally:
            self.supervisor.stop(workers)
            self.bus.close()

    def request_stop(self) -> None:
        self.supervisor.request_stop()
