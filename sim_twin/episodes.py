"""One grasping episode on the twin: a graph run, recorded, until the motion
node's final verdict (a grasp done; every attempt failed; an abort; no feasible grasp),
then a short hold, so that a lifted object must still be in the hand.

Times are on the graph's clock: simulated time in a lockstep graph (the same
run on any machine), the wall clock otherwise.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from deploy.graph import GraphConfig
from deploy.launcher import GraphResult, ProcessLauncher
from deploy.recorder import recorder_spec


@dataclass(frozen=True)
class Episode:
    result: GraphResult
    verdict: str
    """grasp_done | grasp_failed (every attempt) | grasp_aborted (a fault: never retried) | no_feasible_grasp |
    none (the graph stopped, or timed out, first)"""
    reason: str
    """The verdict event's message (why), or why there was none."""
    attempts: int
    seconds: float
    """From the start to the verdict (or to the end of the run), on the graph's clock."""
    wall_seconds: float
    """From launch to the verdict (or the end), on the wall clock: what the run cost."""


def motion_verdict(events, attempts: int):
    """The motion node's final verdict event (Status), or None while it may still try."""
    motion = [e for e in events if e.node == "motion"]
    for final in ("grasp_done", "grasp_aborted", "no_feasible_grasp"):
        found = next((e for e in motion if e.event == final), None)
        if found is not None:
            return found
    failed = [e for e in motion if e.event == "grasp_failed"]
    return failed[attempts - 1] if len(failed) >= attempts else None


def run_episode(graph: GraphConfig, log_path: Path, timeout_s: float = 240.0, hold_s: float = 2.0) -> Episode:
    """Run until the verdict plus `hold_s`, or `timeout_s`, both on the graph's clock."""
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, log_path), **graph.nodes})
    attempts = int(graph.nodes["motion"].params.get("attempts", 1))
    launcher = ProcessLauncher(graph)
    supervisor = launcher.supervisor
    start_ns, wall_start, decided = supervisor.now_ns(), time.monotonic(), []

    def elapsed() -> float:
        return (supervisor.now_ns() - start_ns) / 1e9

    def watch() -> None:
        while elapsed() < timeout_s and not launcher_done.is_set():
            verdict = motion_verdict(list(supervisor.events), attempts)
            if verdict is not None:
                decided.append((verdict, time.monotonic() - wall_start))
                end = (verdict.stamp_ns - start_ns) / 1e9 + hold_s
                while elapsed() < end and not launcher_done.is_set():
                    time.sleep(0.02)
                break
            time.sleep(0.02)
        launcher.request_stop()

    launcher_done = threading.Event()
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    # a lockstep graph also stops by itself at the simulated timeout; a wall-clock one gets a margin
    result = launcher.run(duration_s=timeout_s + hold_s + (0.0 if graph.lockstep else 5.0))
    launcher_done.set()
    watcher.join(5.0)
    tried = sum(e.event == "grasp_approach" for e in result.events if e.node == "motion")
    if decided:
        verdict, wall = decided[0]
        return Episode(result, verdict.event, verdict.message, tried, (verdict.stamp_ns - start_ns) / 1e9, wall)
    why = f"no verdict in {timeout_s:.0f} s" if result.ok else f"graph stopped: {result.reason}"
    return Episode(result, "none", why, tried, elapsed(), time.monotonic() - wall_start)
