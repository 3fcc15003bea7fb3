"""Latency of the grasp generator against issue 5's targets: 16 unconditioned
grasps including IK (<= 1.5 s) and one conditioned update, the closed-loop step
(<= 200 ms, 5 Hz), for the model alone and with AB-TTA, the shipped DGTR's 16
grasps in one pass beside it (alone and refined), and the update
bench/closed_loop.py runs (the FOLLOWING sampler and FOLLOWING_REFINE, with 1 and
4 candidates). Its speed-up is against the default conditioned update as the code
ran it before the closed loop's speed work (`--baseline-rev`, checked out in a
temporary git worktree and timed in a subprocess of the same run, on the same
weights), and against today's default path. Medians of repeated calls on one
object cloud, one torch thread (as the graph's grasp node runs).

The speed must not cost grasps: `--score-objects N` also scores the three
updates on the same conditions - each of the first N test objects' whole
cloud, its first 4 AB-TTA grasps each turned 30 deg about the palm (as
bench/grasp_models.py's conditioned mode), one update per condition with the
same seeds - judged by the twin's harness: the baseline revision's default
update, today's default update and the closed loop's update.

    python bench/grasp_latency.py [--checkpoint CKPT] [--hand leap] [--calls 7] [--baseline-rev 8e90111] [--score-objects 30]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402

from core.object_set import named_object  # noqa: E402
from core.objects import surface_points  # noqa: E402
from deploy.provenance import REPO, checkout_path, file_sha256, provenance  # noqa: E402
from planner.grasp_models import SHIPPED_CHECKPOINTS, model_checkpoint  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from planner.grasp_models.config import FOLLOWING, FOLLOWING_REFINE, ABTTAConfig, SamplingConfig  # noqa: E402
from bench.closed_loop import CANDIDATES, DGTR_CANDIDATES, best_of  # noqa: E402
from bench.grasp_models import turned_about_palm  # noqa: E402

BASELINE_REV = "8e90111"
"""The code before the closed loop's speed work (issue 19 item 3): the default conditioned update then took
196 ms on a 2-core Intel VM and 335 ms on an AMD EPYC one."""

UPDATE_TIMER = """
import json, sys
import numpy as np, torch
from core.object_set import named_object
from core.objects import surface_points
from planner.grasp_models.config import ABTTAConfig
from planner.grasp_models.inference import GraspGenerator
checkpoint, hand, name, calls = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
torch.set_num_threads(1)
cloud = surface_points(named_object(name), 512, seed=0)[0]
generator = GraspGenerator.from_checkpoint(checkpoint, refine=ABTTAConfig())
previous = generator.generate(cloud, hand, 1, seed=0).link_poses[0]
update = [generator.generate(cloud, hand, 1, seed=k, condition=previous).seconds for k in range(calls)]
print(json.dumps(dict(update_ms=float(np.median(update) * 1e3))))
"""
"""Times the default conditioned update with AB-TTA through the API every revision since the baseline has."""

UPDATE_SCORER = """
import sys
import numpy as np, torch
from planner.grasp_models.config import ABTTAConfig
from planner.grasp_models.inference import GraspGenerator
checkpoint, hand, conditions, out = sys.argv[1:5]
torch.set_num_threads(1)
data = np.load(conditions)
generator = GraspGenerator.from_checkpoint(checkpoint, refine=ABTTAConfig())
grasps = [generator.generate(cloud, hand, 1, seed=int(seed), condition=condition)
          for cloud, condition, seed in zip(data["clouds"], data["conditions"], data["seeds"])]
np.savez(out, wrist_pose=np.concatenate([g.wrist_pose for g in grasps]), joints=np.concatenate([g.joints for g in grasps]))
"""
"""The default conditioned update with AB-TTA on given clouds, conditions and seeds, through the same API."""


def at_revision(rev: str, script: str, args: list[str]) -> tuple[str, str]:
    """Runs `script` with `args` on the code at `rev` (a temporary worktree, a subprocess): (commit, stdout)."""
    commit = subprocess.run(["git", "rev-parse", rev], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="latency_baseline_") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(tree), commit], cwd=REPO, check=True)
        try:
            done = subprocess.run([sys.executable, "-c", script, *args], cwd=tree,
                                  env=dict(os.environ, PYTHONPATH=str(tree)), capture_output=True, text=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO, check=True)
    if done.returncode != 0:
        raise SystemExit(f"the baseline at {commit[:12]} failed:\n{done.stderr[-2000:]}")
    return commit, done.stdout


def baseline_update_ms(rev: str, checkpoint: Path, hand: str, object_name: str, calls: int) -> dict:
    """The default conditioned update (with AB-TTA) as the code at `rev` runs it, timed on `checkpoint`."""
    commit, out = at_revision(rev, UPDATE_TIMER, [str(Path(checkpoint).resolve()), hand, object_name, str(calls)])
    return dict(rev=rev, commit=commit, **json.loads(out.strip().splitlines()[-1]))


def score_updates(rev: str, checkpoint: Path, hand: str, objects: int) -> dict:
    """Harness success of one conditioned update per condition (each test object's first 4 AB-TTA grasps
    turned 30 deg about the palm), for the code at `rev`, today's default update and the closed loop's."""
    from core.object_set import load_object_set
    from sim_twin.evaluate import evaluate_grasps
    from sim_twin.harness import Grasp

    ids = [r.id for r in load_object_set().recipes("test")][:objects]
    first = GraspGenerator.from_checkpoint(checkpoint, refine=ABTTAConfig())
    rng = np.random.default_rng(0)
    clouds, conditions, seeds, owners = [], [], [], []
    for i, object_id in enumerate(ids):
        cloud = surface_points(named_object(object_id), first.points, seed=i)[0]
        free = first.generate(cloud, hand, 4, seed=1)
        for k in range(4):
            clouds.append(cloud)
            conditions.append(turned_about_palm(free.link_poses[k], 30.0, rng))
            seeds.append(2 + k)
            owners.append(object_id)
    updates = {}
    with tempfile.TemporaryDirectory(prefix="latency_scores_") as tmp:
        given, taken = Path(tmp) / "conditions.npz", Path(tmp) / "baseline.npz"
        np.savez(given, clouds=np.stack(clouds), conditions=np.stack(conditions), seeds=np.array(seeds))
        commit, _ = at_revision(rev, UPDATE_SCORER, [str(Path(checkpoint).resolve()), hand, str(given), str(taken)])
        with np.load(taken) as data:
            updates[f"baseline {rev}"] = (data["wrist_pose"], data["joints"])
    for name, sampling, refine in (("default update", SamplingConfig(), ABTTAConfig()),
                                   ("closed loop's update", FOLLOWING, FOLLOWING_REFINE)):
        generator = GraspGenerator.from_checkpoint(checkpoint, refine=refine, sampling=sampling)
        grasps = [generator.generate(c, hand, 1, seed=k, condition=p) for c, p, k in zip(clouds, conditions, seeds)]
        updates[name] = (np.concatenate([g.wrist_pose for g in grasps]), np.concatenate([g.joints for g in grasps]))
    joint_names = first.hands[hand].joint_names
    scores = {}
    for name, (wrist, joints) in updates.items():
        batch = [Grasp(o, w, dict(zip(joint_names, map(float, q)))) for o, w, q in zip(owners, wrist, joints)]
        success = [r.success for r in evaluate_grasps(hand, batch, workers=1, progress=False)]
        scores[name] = dict(success_rate=float(np.mean(success)), grasps=len(success))
        print(f"  {name:<24} {scores[name]['success_rate']:>7.1%} of {len(success)} conditioned updates")
    return dict(objects=len(ids), conditions_per_object=4, turn_deg=30.0, baseline_commit=commit, updates=scores)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--object", default="cylinder")
    parser.add_argument("--calls", type=int, default=7)
    parser.add_argument("--baseline-rev", default=BASELINE_REV,
                        help="the revision whose default conditioned update the speed-up is against")
    parser.add_argument("--score-objects", type=int, default=30,
                        help="score the updates on this many test objects (x 4 conditions) by the harness; 0: time only")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "grasp_latency.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    torch.set_num_threads(1)
    cloud = surface_points(named_object(args.object), 512, seed=0)[0]
    baseline = baseline_update_ms(args.baseline_rev, args.checkpoint, args.hand, args.object, args.calls)
    print(f"baseline: the default conditioned update with AB-TTA at {args.baseline_rev}: {baseline['update_ms']:.0f} ms")
    rows = {}
    print(f"{'':<16} {'16 grasps (s)':>14} {'conditioned update (ms)':>24} {'FOLLOWING, 1 (ms)':>18} "
          f"{'FOLLOWING, 4 (ms)':>14}")
    for name, refine, following_refine in (("model alone", None, None),
                                           ("model + AB-TTA", ABTTAConfig(), FOLLOWING_REFINE)):
        generator = GraspGenerator.from_checkpoint(args.checkpoint, refine=refine)
        previous = generator.generate(cloud, args.hand, 1, seed=0).link_poses[0]  # also warms up
        batch = [generator.generate(cloud, args.hand, 16, seed=k).seconds for k in range(args.calls)]
        update = [generator.generate(cloud, args.hand, 1, seed=k, condition=previous).seconds for k in range(args.calls)]
        follower = GraspGenerator.from_checkpoint(args.checkpoint, refine=following_refine, sampling=FOLLOWING)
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
    speedup = baseline["update_ms"] / rows["model + AB-TTA"]["following_update_ms"]
    print(f"the closed loop's update with AB-TTA: {rows['model + AB-TTA']['following_update_ms']:.0f} ms, "
          f"{speedup:.2f}x the baseline's {baseline['update_ms']:.0f} ms (targets: <= 100 ms, >= 3x)")
    dgtr = None
    if args.hand in SHIPPED_CHECKPOINTS["dgtr"]:  # DGTR beside it: 16 grasps in one pass, no IK
        dgtr = model_checkpoint("dgtr", None, args.hand)
        for name, refine in (("DGTR alone", None), ("DGTR + AB-TTA", ABTTAConfig())):
            generator = GraspGenerator.from_checkpoint(dgtr, refine=refine)
            generator.generate(cloud, args.hand, 16, seed=0)  # warm-up
            batch = [generator.generate(cloud, args.hand, 16, seed=k).seconds for k in range(args.calls)]
            rows[name] = dict(grasps16_s=float(np.median(batch)), grasps16_min_s=float(np.min(batch)))
            print(f"{name:<16} {rows[name]['grasps16_s']:>14.3f}")
        # DGTR's closed-loop update, as bench/closed_loop.py --model dgtr runs it (best_of: one pass,
        # FOLLOWING_REFINE, the ranking, the proposal nearest the previous grasp)
        follower = GraspGenerator.from_checkpoint(dgtr, refine=FOLLOWING_REFINE)
        previous = follower.generate(cloud, args.hand, 1, seed=0).link_poses[0]
        for k in range(2):  # warm-up: the refinement's gradient graph is recorded on a shape's second use
            best_of(follower, cloud, args.hand, DGTR_CANDIDATES, k, previous)

        def dgtr_update(seed: int) -> float:
            start = time.perf_counter()
            best_of(follower, cloud, args.hand, DGTR_CANDIDATES, seed, previous)
            return time.perf_counter() - start

        loop = [dgtr_update(k) for k in range(args.calls)]
        rows["DGTR closed-loop update"] = dict(update_ms=float(np.median(loop) * 1e3), update_min_ms=float(np.min(loop) * 1e3))
        print(f"DGTR closed-loop update ({DGTR_CANDIDATES} proposals, FOLLOWING_REFINE, ranked, nearest kept): "
              f"{rows['DGTR closed-loop update']['update_ms']:.0f} ms")
    scores = None
    if args.score_objects:
        print(f"success of the conditioned updates ({args.score_objects} test objects x 4 conditions, the harness):")
        scores = score_updates(args.baseline_rev, args.checkpoint, args.hand, args.score_objects)
    load = os.getloadavg()[0]
    print(f"targets: 16 grasps <= 1.5 s (DGTR: 50 ms alone, 0.5 s refined), conditioned update <= 200 ms; "
          f"load average {load:.1f} on {os.cpu_count()} cores")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = provenance(args.checkpoint, hand=args.hand, object=args.object, calls=args.calls, torch=torch.__version__,
                        closed_loop=dict(candidates=CANDIDATES, sampling=asdict(FOLLOWING),
                                         refine=asdict(FOLLOWING_REFINE)))
    if dgtr is not None:
        record["dgtr"] = dict(path=checkout_path(dgtr), sha256=file_sha256(dgtr))
    args.out.write_text(json.dumps(dict(record, load_average=load, rows=rows, baseline=baseline,
                                        following_speedup_over_baseline=speedup, conditioned_success=scores), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
