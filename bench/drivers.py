"""Driver benchmarks: the LEAP hand driver's read + write cycle through
dynamixel-sdk against the Protocol 2.0 fake bus on a pseudo-terminal (16
motors): achieved cycle rate and latency per sync read, sync write and full
cycle.

    python bench/drivers.py [--cycles 500] [--out bench/results/drivers.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and its name would hide the drivers package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from deploy.messages import JointTargets  # noqa: E402
from drivers.fake_dynamixel import FakeDynamixelBus  # noqa: E402
from drivers.leap_hand import LeapDriverConfig, LeapHandDriver  # noqa: E402
from planner.robots.config import load_robot_config  # noqa: E402


def bench_leap(cycles: int) -> dict:
    with FakeDynamixelBus() as bus:
        driver = LeapHandDriver(load_robot_config("leap", "hand"), LeapDriverConfig(port=bus.port))
        driver.connect()
        reads, writes, full = [], [], []
        names = driver.joint_names
        start = time.perf_counter()
        for k in range(cycles):
            q = np.full(16, 0.2 * np.sin(2 * np.pi * k / cycles))
            t0 = time.perf_counter()
            driver.command(JointTargets(0, "base", names, q))
            t1 = time.perf_counter()
            state = driver.read_state()
            t2 = time.perf_counter()
            writes.append(t1 - t0)
            reads.append(t2 - t1)
            full.append(t2 - t0)
        elapsed = time.perf_counter() - start
        faults = state.faults
        driver.close()
    ms = lambda xs, p: float(np.percentile(xs, p) * 1e3)  # noqa: E731
    return {"device": "LEAP (16 x XC330, fake bus on a pty)", "cycles": cycles, "rate_hz": cycles / elapsed,
            "sync_read_ms_p50": ms(reads, 50), "sync_read_ms_p99": ms(reads, 99),
            "sync_write_ms_p50": ms(writes, 50), "cycle_ms_p50": ms(full, 50), "cycle_ms_p99": ms(full, 99),
            "faults_at_end": list(faults)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=500)
    parser.add_argument("--out", type=Path, default=Path("bench/results/drivers.json"))
    args = parser.parse_args()
    leap = bench_leap(args.cycles)
    print(f"{'device':<38} {'rate Hz':>8} {'read p50':>9} {'read p99':>9} {'write p50':>10} {'cycle p50':>10} {'p99':>7}")
    print(f"{leap['device']:<38} {leap['rate_hz']:>8.0f} {leap['sync_read_ms_p50']:>9.2f} {leap['sync_read_ms_p99']:>9.2f} "
          f"{leap['sync_write_ms_p50']:>10.2f} {leap['cycle_ms_p50']:>10.2f} {leap['cycle_ms_p99']:>7.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": f"{platform.machine()}, {os.cpu_count()} cores",
                                    "date": time.strftime("%Y-%m-%d"), "leap": leap}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
