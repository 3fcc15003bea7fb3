"""Motion benchmarks: PlaCo whole-body IK (per iteration and per converged
solve, with and without collision constraints), Ruckig per control cycle for
all 23 arm + hand joints, and the control loop's period jitter at 250 Hz when
it runs as its own process (the graph runtime) next to a busy grasp-model
process, against a bare Python loop in the same run, with the hypervisor's
steal time alongside (on a VM it, not the runtime, sets the floor).

    python bench/motion.py [--solves 50] [--seconds 10] [--out bench/results/motion.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from core.robots.description import load_assembly
from core.robots.limits import JointLimits
from deploy.graph import graph_from_dict
from deploy.launcher import ProcessLauncher
from planner.motion.grasp_execution import hand_target
from planner.motion.trajectory import OnlineTrajectory
from planner.motion.whole_body_ik import WholeBodyIK, WholeBodyIKConfig


def targets(ik: WholeBodyIK, n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    palm = ik.assembly.palm_link
    out = []
    while len(out) < n:
        q = ik.home.copy()
        q[:7] += rng.uniform(-0.6, 0.6, 7)
        q[7:] = 0.5 * rng.uniform(ik.lower[7:], ik.upper[7:])
        q = np.clip(q, ik.lower, ik.upper)
        frames = ik.forward(q, ik.assembly.hand.link_names)
        if min(f[2, 3] for f in frames.values()) > 0.03 and ik.min_clearance() > 0.01:
            out.append(hand_target(ik, frames[palm], q[7:]))
    return out


def bench_ik(assembly, n: int) -> list[dict]:
    rows = []
    reference = WholeBodyIK(assembly)
    cases = targets(reference, n)
    for collisions in (False, True):
        ik = WholeBodyIK(assembly, WholeBodyIKConfig(collisions=collisions))
        results = [ik.solve(t, ik.home) for t in cases]
        iterations = sum(r.iterations for r in results)
        seconds = np.array([r.seconds for r in results])
        converged = [r for r in results if r.converged]
        rows.append({"collisions": collisions, "solves": n, "converged": len(converged),
                     "ms_per_iteration": float(seconds.sum() / iterations * 1e3),
                     "ms_per_converged_solve_median": float(np.median([r.seconds for r in converged]) * 1e3),
                     "ms_per_converged_solve_p90": float(np.percentile([r.seconds for r in converged], 90) * 1e3),
                     "seeds": {s: sum(r.seed == s for r in converged) for s in sorted({r.seed for r in converged})}})
    return rows


def bench_ruckig(assembly, cycles: int = 5000) -> dict:
    limits = JointLimits.from_joints(assembly.joints)
    start = np.asarray(assembly.home())
    goal = np.clip(start + 0.5, limits.lower, limits.upper)
    online = OnlineTrajectory(limits, 0.004, start)
    online.set_target(goal)
    t0 = time.perf_counter()
    for _ in range(cycles):
        online.step()
    step = (time.perf_counter() - t0) / cycles
    t0 = time.perf_counter()
    for k in range(cycles):  # a new target every cycle: a full recalculation each time
        online.set_target(goal if k % 2 else start)
        online.step()
    replan = (time.perf_counter() - t0) / cycles
    return {"dofs": len(start), "us_per_cycle": step * 1e6, "us_per_cycle_with_new_target": replan * 1e6}


def steal_fraction(run) -> tuple:
    """run() and the share of CPU time the hypervisor took meanwhile (/proc/stat steal; 0 off Linux)."""
    def counters():
        try:
            fields = [int(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
        except OSError:
            return [0] * 8
        return fields
    before = counters()
    result = run()
    delta = [b - a for a, b in zip(before, counters())]
    return result, (delta[7] / sum(delta) if sum(delta) else 0.0)


def jitter_stats(ticks: np.ndarray, period: float) -> dict:
    periods = np.diff(ticks[50:])  # skip the start-up
    error = np.abs(periods - period) * 1e3
    return {"ticks": int(len(ticks)), "period_ms_mean": float(periods.mean() * 1e3),
            "jitter_ms_p50": float(np.percentile(error, 50)), "jitter_ms_p99": float(np.percentile(error, 99)),
            "jitter_ms_max": float(error.max())}


def bare_loop(seconds: float, period: float = 0.004) -> np.ndarray:
    """The baseline: a bare Python loop sleeping to each deadline, no graph runtime."""
    ticks, wake = [], threading.Event()
    next_tick = time.monotonic()
    end = next_tick + seconds
    while next_tick < end:
        wake.wait(max(0.0, next_tick - time.monotonic()))
        ticks.append(time.monotonic())
        next_tick += period
    return np.array(ticks)


def graph_loop(seconds: float, busy: bool, scheduling: dict) -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ticks.npy"
        nodes = {"control": {"class": "deploy.probe_nodes.ControlProbe", "rate_hz": 250.0, "params": {"out": str(out)},
                             **scheduling}}
        if busy:
            nodes["grasp_model"] = {"class": "deploy.probe_nodes.BusyModel", "rate_hz": 100.0, "heartbeat_timeout_s": 30.0}
        ProcessLauncher(graph_from_dict({"name": f"jitter{os.getpid()}", "nodes": nodes})).run(duration_s=seconds)
        return np.load(out)


JITTER_CASES = {  # name -> the control node's scheduling fields (None: the bare-loop baseline)
    "bare Python loop": None,
    "graph node": {},
    "graph node, SCHED_FIFO 50": {"realtime_priority": 50},
    "graph node, SCHED_FIFO 50, CPU 1": {"realtime_priority": 50, "cpus": [1]},
}


def bench_jitter(seconds: float) -> list[dict]:
    rows = []
    for name, scheduling in JITTER_CASES.items():
        for busy in (False, True) if scheduling is not None else (False,):
            run = (lambda: bare_loop(seconds)) if scheduling is None else (lambda: graph_loop(seconds, busy, scheduling))
            ticks, steal = steal_fraction(run)
            rows.append({"case": name, "busy_model_process": busy, "steal": steal, **jitter_stats(ticks, 0.004)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--solves", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=Path("bench/results/motion.json"))
    args = parser.parse_args()
    assembly = load_assembly("leap", "xarm7")
    ik_rows = bench_ik(assembly, args.solves)
    ruckig = bench_ruckig(assembly)
    jitter = bench_jitter(args.seconds)
    print(f"{'PlaCo':<18} {'conv':>6} {'ms/iter':>8} {'ms/solve p50':>13} {'p90':>7}  seeds")
    for r in ik_rows:
        name = "with collisions" if r["collisions"] else "no collisions"
        print(f"{name:<18} {r['converged']:>3}/{r['solves']:<2} {r['ms_per_iteration']:>8.3f} "
              f"{r['ms_per_converged_solve_median']:>13.2f} {r['ms_per_converged_solve_p90']:>7.2f}  {r['seeds']}")
    print(f"Ruckig, {ruckig['dofs']} DoF: {ruckig['us_per_cycle']:.1f} us/cycle, "
          f"{ruckig['us_per_cycle_with_new_target']:.1f} us/cycle with a new target every cycle")
    print(f"{'250 Hz loop':<34} {'busy model':>10} {'ticks':>6} {'period ms':>10} {'jitter p50':>11} {'p99':>7} "
          f"{'max':>7} {'steal':>6}")
    for j in jitter:
        print(f"{j['case']:<34} {'yes' if j['busy_model_process'] else 'no':>10} {j['ticks']:>6} "
              f"{j['period_ms_mean']:>10.3f} {j['jitter_ms_p50']:>11.3f} {j['jitter_ms_p99']:>7.3f} "
              f"{j['jitter_ms_max']:>7.3f} {j['steal']:>6.1%}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": f"{platform.machine()}, {os.cpu_count()} cores",
                                    "date": time.strftime("%Y-%m-%d"), "placo": ik_rows, "ruckig": ruckig,
                                    "control_loop": jitter}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
