"""Closed-loop grasping of a moving object, the protocol of T(R,O) Sec. IV-E / Tab. IV, hand only: every
0.25 s for 30 steps the object moves (5 cm/s, or a random perturbation of up to 1.25 cm and 30 deg per step,
sim_twin/object_motion.py) and the model re-generates the grasp conditioned on the previous one, carried
into the object's new frame (closed loop); open loop keeps the first grasp where it was in the world. The
final grasp, in the object's final frame, is judged by the twin's success harness. The 30 test objects.

    python bench/closed_loop.py [--objects 30] [--steps 30] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.object_set import load_object_set  # noqa: E402
from core.object_set import named_object  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_data.loader import object_cloud  # noqa: E402
from planner.grasp_models import model_checkpoint  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from sim_twin.evaluate import evaluate_grasps  # noqa: E402
from sim_twin.harness import Grasp  # noqa: E402
from sim_twin.object_motion import ConstantVelocity, RandomPerturbation  # noqa: E402


def follow(generator: GraspGenerator, cloud: np.ndarray, hand: str, poses: list[np.ndarray], seed: int):
    """(closed-loop final grasp, open-loop final grasp), each (wrist 4x4, joints) in the final object frame."""
    first = generator.generate(cloud, hand, 1, seed=seed)
    links, wrist, joints = first.link_poses[0], first.wrist_pose[0], first.joints[0]
    for k in range(1, len(poses)):
        carried = np.linalg.inv(poses[k]) @ poses[k - 1]  # the previous object frame in the new one
        update = generator.generate(cloud, hand, 1, seed=seed + k, condition=carried @ links)
        links, wrist, joints = update.link_poses[0], update.wrist_pose[0], update.joints[0]
    open_wrist = np.linalg.inv(poses[-1]) @ poses[0] @ first.wrist_pose[0]
    return (wrist, joints), (open_wrist, first.joints[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "closed_loop.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    generator = GraspGenerator.from_checkpoint(args.checkpoint)
    names = generator.hands[args.hand].joint_names
    motions = {"5 cm/s": ConstantVelocity(steps=args.steps), "perturbation": RandomPerturbation(steps=args.steps)}
    ids = [r.id for r in load_object_set().recipes("test")][:args.objects]
    grasps, keys = [], []
    for i, object_id in enumerate(tqdm(ids, desc="objects")):
        cloud = object_cloud(named_object(object_id), generator.points, np.random.default_rng(i), False)
        for motion, script in motions.items():
            closed, opened = follow(generator, cloud, args.hand, script.poses(np.eye(4), seed=i), seed=100 * i)
            for loop, (wrist, joints) in (("closed", closed), ("open", opened)):
                grasps.append(Grasp(object_id, wrist, dict(zip(names, map(float, joints)))))
                keys.append((object_id, motion, loop))
    results = evaluate_grasps(args.hand, grasps, workers=args.workers, progress=True)
    rows = [dict(object=o, motion=m, loop=l, success=bool(r.success)) for (o, m, l), r in zip(keys, results)]
    table = {f"{m} {l}": float(np.mean([r["success"] for r in rows if r["motion"] == m and r["loop"] == l]))
             for m in motions for l in ("closed", "open")}
    print(f"{'motion':<14} {'closed loop':>11} {'open loop':>9}   ({len(ids)} test objects, {args.steps} steps)")
    for m in motions:
        print(f"{m:<14} {table[f'{m} closed']:>11.1%} {table[f'{m} open']:>9.1%}")
    mean_closed = float(np.mean([table[f"{m} closed"] for m in motions]))
    print(f"closed loop averaged over both motions: {mean_closed:.1%}")
    record = provenance(args.checkpoint, hand=args.hand, objects=len(ids), steps=args.steps)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(record, table=table, closed_mean=mean_closed, grasps=rows), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
