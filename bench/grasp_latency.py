"""Latency of the grasp generator against issue 5's targets: 16 unconditioned
grasps including IK (<= 1.5 s) and one conditioned update, the closed-loop step
(<= 200 ms, 5 Hz), for the model alone and with AB-TTA, the shipped DGTR's 16
grasps in one pass beside it (alone and refined), and the update
bench/closed_loop.py runs (the FOLLOWING sampler, with 1 and 4 candidates; the
speed-up is against today's default path, measured in the same run); medians of repeated
calls on one object cloud, one torch thread (as the graph's grasp node runs).

    python bench/grasp_latency.py [--checkpoint CKPT] [--hand leap] [--calls 7]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402

from core.object_set import named_object  # noqa: E402
from core.objects import surface_points  # noqa: E402
from deploy.provenance import file_sha256, provenance  # noqa: E402
from planner.grasp_models import SHIPPED_CHECKPOINTS, model_checkpoint  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from planner.grasp_models.config import FOLLOWING, ABTTAConfig  # noqa: E402
from bench.closed_loop import CANDIDATES  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--object", default="cylinder")
    parser.add_argument("--calls", type=int, default=7)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "grasp_latency.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    torch.set_num_threads(1)
    cloud = surface_points(named_object(args.object), 512, seed=0)[0]
    rows = {}
    print(f"{'':<16} {'16 grasps (s)':>14} {'conditioned update (ms)':>24} {'FOLLOWING, 1 (ms)':>18} "
          f"{'FOLLOWING, 4 (ms)':>14}")
    for name, refine in (("model alone", None), ("model + AB-TTA", ABTTAConfig())):
        generator = GraspGenerator.from_checkpoint(args.checkpoint, refine=refine)
        previous = generator.generate(cloud, args.hand, 1, seed=0).link_poses[0]  # also warms up
        batch = [generator.generate(cloud, args.hand, 16, seed=k).seconds for k in range(args.calls)]
        update = [generator.generate(cloud, args.hand, 1, seed=k, condition=previous).seconds for k in range(args.calls)]
        follower = GraspGenerator.from_checkpoint(args.checkpoint, refine=refine, sampling=FOLLOWING)
        one = [follower.generate(cloud, args.hand, 1, seed=k, condition=previous).seconds for k in range(args.calls)]
        several = np.repeat(previous[None], CANDIDATES, 0)
        loop = [follower.generate(cloud, args.hand, len(several), seed=k, condition=several).seconds
                for k in range(args.calls)]
        rows[name] = dict(grasps16_s=float(np.median(batch)), grasps16_min_s=float(np.min(batch)),
                          conditioned_update_ms=float(np.median(update) * 1e3),
                          conditioned_update_min_ms=float(np.min(update) * 1e3),
                          following_update_ms=float(np.median(one) * 1e3),
                          closed_loop_update_ms=float(np.median(loop) * 1e3))
        r = rows[name]
        r["following_speedup"] = r["conditioned_update_ms"] / r["following_update_ms"]
        print(f"{name:<16} {r['grasps16_s']:>14.2f} {r['conditioned_update_ms']:>24.0f} "
              f"{r['following_update_ms']:>10.0f} ({r['following_speedup']:.2f}x) {r['closed_loop_update_ms']:>14.0f}")
    dgtr = None
    if args.hand in SHIPPED_CHECKPOINTS["dgtr"]:  # DGTR beside it: 16 grasps in one pass, no IK
        dgtr = model_checkpoint("dgtr", None, args.hand)
        for name, refine in (("DGTR alone", None), ("DGTR + AB-TTA", ABTTAConfig())):
            generator = GraspGenerator.from_checkpoint(dgtr, refine=refine)
            generator.generate(cloud, args.hand, 16, seed=0)  # warm-up
            batch = [generator.generate(cloud, args.hand, 16, seed=k).seconds for k in range(args.calls)]
            rows[name] = dict(grasps16_s=float(np.median(batch)), grasps16_min_s=float(np.min(batch)))
            print(f"{name:<16} {rows[name]['grasps16_s']:>14.3f}")
    load = os.getloadavg()[0]
    print(f"targets: 16 grasps <= 1.5 s (DGTR: 50 ms alone, 0.5 s refined), conditioned update <= 200 ms; "
          f"load average {load:.1f} on {os.cpu_count()} cores")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = provenance(args.checkpoint, hand=args.hand, object=args.object, calls=args.calls, torch=torch.__version__,
                        closed_loop=dict(candidates=CANDIDATES, sampling=asdict(FOLLOWING)))
    if dgtr is not None:
        record["dgtr"] = dict(path=str(dgtr), sha256=file_sha256(dgtr))
    args.out.write_text(json.dumps(dict(record, load_average=load, rows=rows), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
