"""One grasping episode on the twin: a graph run, recorded, until the motion
node's final verdict (a grasp done; every attempt failed; an abort; no feasible grasp),
then a short hold, so that a lifted object must still be in the hand."""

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
    attempts: int
    seconds: float
    """From launch to the verdict (or to the end of the run)."""


def motion_verdict(events, attempts: int) -> str | None:
    names = [e.event for e in events if e.node == "motion"]
    if "grasp_done" in names:
        return "grasp_done"
    for final in ("grasp_aborted", "no_feasible_grasp"):
        if final in names:
            return final
    if names.count("grasp_failed") >= attempts:
        return "grasp_failed"
    return None


def run_episode(graph: GraphConfig, log_path: Path, timeout_s: float = 240.0, hold_s: float = 2.0) -> Episode:
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, log_path), **graph.nodes})
    attempts = int(graph.nodes["motion"].params.get("attempts", 1))
    launcher = ProcessLauncher(graph)
    start, decided = time.monotonic(), []

    def watch() -> None:
        while time.monotonic() - start < timeout_s:
            verdict = motion_verdict(list(launcher.supervisor.events), attempts)
            if verdict is not None:
                decided.append((verdict, time.monotonic() - start))
                time.sleep(hold_s)
                break
            time.sleep(0.05)
        launcher.request_stop()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    result = launcher.run(duration_s=timeout_s + hold_s + 5.0)
    watcher.join(hold_s + 5.0)
    tried = sum(e.event == "grasp_approach" for e in result.events if e.node == "motion")
    verdict, seconds = decided[0] if decided else ("none", time.monotonic() - start)
    return Episode(result, verdict, tried, seconds)
