"""Twin benchmarks: real-time factor of the arm + hand + object scene at 240 Hz
physics with 15 Hz depth, depth frame time per resolution, and success-harness
throughput.

    python bench/twin.py [--out bench/results/twin.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from core.messages import JointTargets
from core.object_set import named_object
from core.robots.description import load_assembly
from sim_twin.camera import TwinCamera, TwinCameraConfig
from sim_twin.depth_camera import DepthNoise
from sim_twin.drivers import SimJointDriver
from sim_twin.evaluate import evaluate_grasps
from sim_twin.harness import Grasp, GraspHarness
from sim_twin.scene import TwinScene

FINGERS = ["1", "2", "3", "5", "6", "7", "9", "10", "11"]


def _median_time(fn, repeats: int) -> float:
    fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return float(np.median(samples))


def realtime_factor(seconds: float = 5.0) -> dict:
    assembly = load_assembly("leap", "xarm7")
    twin = TwinScene(assembly)
    twin.add_object(named_object("cylinder"), (0.55, 0.0))
    arm, hand = SimJointDriver(twin, assembly.arm.config), SimJointDriver(twin, assembly.hand.config)
    camera = TwinCamera(twin)
    for device in (arm, hand, camera):
        device.connect()
    home = np.asarray(assembly.arm.config.home_vector())
    physics_hz, control_every, depth_every = 240, 2, 16  # 120 Hz commands, 15 Hz depth
    steps = int(seconds * physics_hz)
    wall = time.perf_counter()
    for k in range(steps):
        if k % control_every == 0:
            t = k / physics_hz
            arm.command(JointTargets(0, "link_base", arm.joint_names, home + 0.3 * np.sin(2 * np.pi * 0.25 * t)))
            hand.command(JointTargets(0, "base", ("1", "5", "9"), np.full(3, 0.6 + 0.5 * np.sin(2 * np.pi * 0.5 * t))))
        if k % depth_every == 0:
            camera.read_frame()
        twin.step()
    wall = time.perf_counter() - wall
    return dict(metric="real-time factor (240 Hz physics, 120 Hz commands, 15 Hz 640x480 depth)",
                value=seconds / wall, unit="x")


def depth_frame_times() -> list[dict]:
    twin = TwinScene(load_assembly("leap", "xarm7"))
    twin.add_object(named_object("cylinder"), (0.55, 0.0))
    rows = []
    for width, height in ((640, 480), (320, 240)):
        for noisy in (False, True):
            base = TwinCameraConfig()
            config = replace(base, intrinsics=base.intrinsics.scaled(width, height), noise=DepthNoise(enabled=noisy))
            camera = TwinCamera(twin, config)
            camera.connect()
            t = _median_time(camera.read_frame, 20)
            rows.append(dict(metric=f"depth frame {width}x{height}" + (" + noise" if noisy else ""), value=t * 1e3, unit="ms"))
    return rows


def harness_throughput() -> list[dict]:
    harness = GraspHarness(load_assembly("leap"))
    rot = np.stack([[-1, 0, 0], [0, 0, 1], [0, 1, 0]], axis=1).astype(float)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = -rot @ np.array([0.0347 + 0.032, 0.0, 0.10])
    open_hand = {n: 0.0 for n in harness.joint_names}
    power = harness.close_on_object(Grasp("cylinder", pose, open_hand), FINGERS)
    far = pose.copy()
    far[:3, 3] -= rot[:, 0] * 0.1
    rows = []
    for name, grasp in (("passing grasp (all 6 pushes)", power), ("failing grasp (stops early)", Grasp("cylinder", far, open_hand))):
        t = _median_time(lambda: harness.evaluate(grasp), 5)
        rows.append(dict(metric=f"harness, 1 process, {name}", value=1.0 / t, unit="grasps/s"))
    grasps = [power] * 16
    for workers in (1, 2):
        t0 = time.perf_counter()
        evaluate_grasps("leap", grasps, workers=workers, progress=False)
        rows.append(dict(metric=f"harness, {workers} worker(s), 16 passing grasps incl. start-up",
                         value=len(grasps) / (time.perf_counter() - t0), unit="grasps/s"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "twin.json")
    args = parser.parse_args()
    rows = [realtime_factor(), *depth_frame_times(), *harness_throughput()]
    width = max(len(r["metric"]) for r in rows)
    for r in rows:
        print(f"{r['metric']:<{width}}  {r['value']:>9.2f} {r['unit']}")
    machine = dict(platform=platform.platform(), cpus=os.cpu_count(), torch=torch.__version__)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(machine=machine, rows=rows), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
