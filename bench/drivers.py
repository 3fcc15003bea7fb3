"""Driver benchmarks: the LEAP hand driver's read + write cycle through
dynamixel-sdk against the Protocol 2.0 fake bus on a pseudo-terminal (16
motors): achieved cycle rate and latency per sync read, sync write and full
cycle; and the Allegro driver's 333 Hz PD loop against the fake hand on
python-can's virtual bus.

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

from core.messages import JointTargets  # noqa: E402
from core.robots.config import load_robot_config  # noqa: E402
from drivers.allegro_hand import AllegroDriverConfig, AllegroHandDriver  # noqa: E402
from drivers.fake_allegro import FakeAllegro  # noqa: E402
from drivers.fake_dynamixel import FakeDynamixelBus  # noqa: E402
from drivers.leap_hand import LeapDriverConfig, LeapHandDriver  # noqa: E402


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


def bench_allegro(seconds: float) -> dict:
    robot = load_robot_config("allegro", "hand")
    fake = FakeAllegro(channel="allegro-bench", positions=robot.home_vector()).start()
    driver = AllegroHandDriver(robot, AllegroDriverConfig(interface="virtual", channel="allegro-bench"))
    driver.connect()
    start_cycles, t0 = driver.cycles, time.perf_counter()
    time.sleep(seconds)
    rate = (driver.cycles - start_cycles) / (time.perf_counter() - t0)
    cycle = np.array(driver.cycle_seconds[10:])
    driver.close()
    fake.stop()
    return {"device": "Allegro V4 (fake hand, python-can virtual bus)", "target_hz": driver.config.loop_hz,
            "rate_hz": rate, "cycle_ms_p50": float(np.median(cycle) * 1e3), "cycle_ms_p99": float(np.percentile(cycle, 99) * 1e3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=500)
    parser.add_argument("--out", type=Path, default=Path("bench/results/drivers.json"))
    args = parser.parse_args()
    leap = bench_leap(args.cycles)
    allegro = bench_allegro(5.0)
    print(f"{'device':<38} {'rate Hz':>8} {'read p50':>9} {'read p99':>9} {'write p50':>10} {'cycle p50':>10} {'p99':>7}")
    print(f"{leap['device']:<38} {leap['rate_hz']:>8.0f} {leap['sync_read_ms_p50']:>9.2f} {leap['sync_read_ms_p99']:>9.2f} "
          f"{leap['sync_write_ms_p50']:>10.2f} {leap['cycle_ms_p50']:>10.2f} {leap['cycle_ms_p99']:>7.2f}")
    print(f"{allegro['device']}: PD loop {allegro['rate_hz']:.0f} Hz (target {allegro['target_hz']:.0f}), "
          f"cycle p50 {allegro['cycle_ms_p50']:.2f} ms, p99 {allegro['cycle_ms_p99']:.2f} ms")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": f"{platform.machine()}, {os.cpu_count()} cores",
                                    "date": time.strftime("%Y-%m-%d"), "leap": leap, "allegro": allegro}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
