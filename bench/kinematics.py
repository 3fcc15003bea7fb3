"""Batched FK timings: floating hand (batches of 1, 64, 1024) and arm + hand,
torch FK against PlaCo/pinocchio FK of the same composed URDF.

    python bench/kinematics.py [--device cpu|cuda] [--out bench/results/kinematics.json]

Prints a table and writes machine-readable results.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from core.robots.kinematics import Kinematics, pose_matrix
from core.robots.placo_model import WholeBodyModel


def _time(fn, min_seconds: float = 0.3, device: str = "cpu") -> float:
    """Median seconds per call over repeated runs of at least min_seconds in total."""
    fn()
    samples, start = [], time.perf_counter()
    while time.perf_counter() - start < min_seconds or len(samples) < 5:
        t0 = time.perf_counter()
        fn()
        if device == "cuda":
            torch.cuda.synchronize()
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return samples[len(samples) // 2]


def run(device: str) -> list[dict]:
    rows = []
    torch.manual_seed(0)
    for hand_name in ("leap", "allegro"):
        hand = HandModel(load_assembly(hand_name), device=device)
        for batch in (1, 64, 1024):
            q = hand.kinematics.random_joints(batch)
            wrist = pose_matrix(torch.randn(batch, 3, device=device) * 0.1, torch.randn(batch, 3, device=device))
            t = _time(lambda: hand.link_poses(q, wrist), device=device)
            rows.append(dict(model=f"{hand_name} (floating)", op="FK", batch=batch, ms=t * 1e3, us_per_item=t * 1e6 / batch))
            poses = hand.link_poses(q, wrist)
            pts = torch.randn(batch, 512, 3, device=device) * 0.1 + wrist[:, None, :3, 3]
            t = _time(lambda: hand.signed_distance(pts, poses), device=device)
            rows.append(dict(model=f"{hand_name} (floating)", op="SDF 512 pts", batch=batch, ms=t * 1e3, us_per_item=t * 1e6 / batch))

        assembly = load_assembly(hand_name, "xarm7")
        kin = Kinematics(assembly, device=device)
        for batch in (1, 1024):
            q = kin.random_joints(batch)
            t = _time(lambda: kin.forward(q), device=device)
            rows.append(dict(model=f"xarm7+{hand_name}", op="FK torch", batch=batch, ms=t * 1e3, us_per_item=t * 1e6 / batch))
        body = WholeBodyModel(assembly)
        q1 = kin.random_joints(1)[0].tolist()
        t = _time(lambda: body.set_joints(q1))
        rows.append(dict(model=f"xarm7+{hand_name}", op="FK placo", batch=1, ms=t * 1e3, us_per_item=t * 1e6))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "kinematics.json")
    args = parser.parse_args()
    rows = run(args.device)
    print(f"{'model':<22}{'op':<14}{'batch':>6}{'ms/call':>10}{'us/item':>10}")
    for r in rows:
        print(f"{r['model']:<22}{r['op']:<14}{r['batch']:>6}{r['ms']:>10.3f}{r['us_per_item']:>10.2f}")
    machine = dict(
        platform=platform.platform(), processor=platform.processor() or platform.machine(), cpus=os.cpu_count(),
        torch=torch.__version__, torch_threads=torch.get_num_threads(), device=args.device,
        gpu=torch.cuda.get_device_name() if args.device == "cuda" else None,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(machine=machine, rows=rows), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
