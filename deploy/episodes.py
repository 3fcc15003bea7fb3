"""One grasping episode on the twin: a graph run, recorded, until the motion
node's final verdict (lifted and held; no feasible grasp; every attempt
failed, with why; a fault), then a short hold, so that a lifted object must
still be in the hand when the log ends.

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
    """The motion node's outcome (planner.nodes.motion.MotionNode: lifted, no_feasible_grasp, no_contact, slipped,
    timeout, fault), or none (the graph stopped, or timed out, first)."""
    reason: str
    """Why, as the verdict says it, or why there was none."""
    attempts: int
    seconds: float
    """From the start to the verdict (or to the end of the run), on the graph's clock."""
    wall_seconds: float
    """From launch to the verdict (or the end), on the wall clock: what the run cost."""


def motion_verdict(events):
    """The motion node's verdict event (Status), or None while it may still try."""
    return next((e for e in events if e.node == "motion" and e.event == "verdict"), None)


def ends_an_attempt(status) -> bool:
    """The motion node's attempt is over: it ended (done, failed, aborted), or a verdict came without one (no
    feasible grasp). A dry run has shown its plan then: nothing moves, so its approach times out."""
    return status.node == "motion" and status.event in ("grasp_done", "grasp_failed", "grasp_aborted", "verdict")


def run_episode(graph: GraphConfig, log_path: Path, timeout_s: float = 240.0, hold_s: float = 1.0) -> Episode:
    """Run until the verdict plus `hold_s`, or `timeout_s`, both on the graph's clock."""
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, log_path), **graph.nodes})
    launcher = ProcessLauncher(graph)
    supervisor = launcher.supervisor
    start_ns, wall_start, decided = supervisor.now_ns(), time.monotonic(), []

    def elapsed() -> float:
        return (supervisor.now_ns() - start_ns) / 1e9

    def watch() -> None:
        while elapsed() < timeout_s and not launcher_done.is_set():
            verdict = motion_verdict(list(supervisor.events))
            if verdict is not None:
                decided.append(time.monotonic() - wall_start)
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
    tried = sum(e.event == "grasp_selected" for e in result.events if e.node == "motion")
    verdict = motion_verdict(result.events)  # also when the graph ended the run itself at the verdict
    if verdict is not None:
        outcome, _, why = verdict.message.partition(": ")
        wall = decided[0] if decided else time.monotonic() - wall_start
        return Episode(result, outcome, why, tried, (verdict.stamp_ns - start_ns) / 1e9, wall)
    why = f"no verdict in {timeout_s:.0f} s" if result.ok else f"graph stopped: {result.reason}"
    return Episode(result, "none", why, tried, elapsed(), time.monotonic() - wall_start)
