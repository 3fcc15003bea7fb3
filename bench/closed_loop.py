"""Closed-loop grasping of a moving object, the protocol of T(R,O) Sec. IV-E / Tab. IV, hand only: every
0.25 s for 30 steps the object moves (5 cm/s, or a random perturbation of up to 1.25 cm and 30 deg per step,
sim_twin/object_motion.py) and the model re-generates the grasp conditioned on the previous one, carried
into the object's new frame (closed loop); open loop keeps the first grasp where it was in the world. The
final grasp, in the object's final frame, is judged by the twin's success harness. The 30 test objects.
Beside success, how far the grasp target jumps in the world from one update to the next (the palm's turn and
the wrist's shift): what an arm following the updates has to track.

    python bench/closed_loop.py [--objects 30] [--steps 30] [--workers 2] [--guidance 0.2] [--condition-steps 10] [--refine-steps 10] [--candidates 4]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.object_set import load_object_set  # noqa: E402
from core.object_set import named_object  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_data.loader import object_cloud  # noqa: E402
from planner.grasp_models import SHIPPED_CHECKPOINTS, model_checkpoint  # noqa: E402
from planner.grasp_models.config import FOLLOWING, FOLLOWING_REFINE, ABTTAConfig  # noqa: E402
from planner.grasp_models.inference import GeneratedGrasps, GraspGenerator, contact_ranking  # noqa: E402
from sim_twin.evaluate import evaluate_grasps  # noqa: E402
from sim_twin.harness import Grasp  # noqa: E402
from sim_twin.object_motion import ConstantVelocity, RandomPerturbation  # noqa: E402


CANDIDATES = 4
"""Grasps proposed per update (validation: 4 with g_s 0.2 held 95 % of the closed loops, 1 held 85 %)."""

DGTR_CANDIDATES = 16
"""DGTR's proposals per update: one forward pass of its 16 queries."""


def best_of(generator: GraspGenerator, cloud: np.ndarray, hand: str, candidates: int, seed: int,
            condition: np.ndarray | None, previous: GeneratedGrasps | None = None):
    """One grasp of `candidates` proposals: unconditioned, the best by contacts and penetration on the cloud
    (DGTR*'s ranking); conditioned, of those the ranking puts first (clear of the cloud, then most contacts) the
    one whose palm is nearest the condition's, so that the target moves no more than it must. A model that
    takes no condition (DGTR) is conditioned by that choice alone. `previous`: the last target carried into
    the object's frame, ranked beside the proposals (kept unless they outrank it)."""
    cond = None if condition is None or not generator.conditioned else np.repeat(condition[None], candidates, 0)
    grasps = generator.generate(cloud, hand, candidates, seed=seed, condition=cond)
    if previous is not None:
        grasps = replace(grasps, **{f: np.concatenate([getattr(grasps, f), getattr(previous, f)])
                                    for f in ("wrist_pose", "joints", "link_poses", "ik_error")})
        candidates += 1
    model = generator.hands[hand]
    order = contact_ranking(grasps, cloud, model)
    if condition is None or candidates == 1:
        return grasps.take(order[:1])
    good = order[: max(1, (candidates + 1) // 2)]
    palm = model.link_names.index(model.kinematics.assembly.palm_link)
    distance = [jump(condition[palm], grasps.link_poses[i, palm]) for i in good]
    # a 30 deg turn of the palm weighs as much as a 30 mm shift
    return grasps.take(good[[int(np.argmin([turn + shift for turn, shift in distance]))]])


def jump(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """(deg, mm) between two 4x4 poses."""
    turn = before[:3, :3].T @ after[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1.0, 1.0)))
    return float(angle), float(1e3 * np.linalg.norm(after[:3, 3] - before[:3, 3]))


def follow(start: GraspGenerator, updates: GraspGenerator, closing: GraspGenerator, cloud: np.ndarray, hand: str,
           poses: list[np.ndarray], seed: int, candidates: int, closing_candidates: int, keep: bool = False):
    """(closed-loop final grasp, open-loop final grasp, the closed loop's target jumps per update): the first
    grasp from `start` (unconditioned, refined in full), every later one from `updates`, the last - the grasp
    the hand closes on - from `closing` of `closing_candidates`; each grasp (wrist 4x4, joints) in the final
    object frame, each jump (palm deg, wrist mm) in the world. `keep`: each update ranks the last target, carried
    into the object's new frame, beside its proposals (`best_of`'s `previous`)."""
    palm = updates.hands[hand].link_names.index(updates.hands[hand].kinematics.assembly.palm_link)
    first = best_of(start, cloud, hand, candidates, seed, None)
    links, wrist, joints = first.link_poses[0], first.wrist_pose[0], first.joints[0]
    target = first
    jumps = []
    for k in range(1, len(poses)):
        carried = np.linalg.inv(poses[k]) @ poses[k - 1]  # the previous object frame in the new one
        last = k == len(poses) - 1
        kept = replace(target, wrist_pose=carried @ target.wrist_pose, link_poses=carried @ target.link_poses) if keep else None
        update = best_of(closing if last else updates, cloud, hand, closing_candidates if last else candidates,
                         seed + k, carried @ links, kept)
        target = update
        turn, _ = jump(poses[k - 1] @ links[palm], poses[k] @ update.link_poses[0, palm])
        _, shift = jump(poses[k - 1] @ wrist, poses[k] @ update.wrist_pose[0])
        jumps.append((turn, shift))
        links, wrist, joints = update.link_poses[0], update.wrist_pose[0], update.joints[0]
    open_wrist = np.linalg.inv(poses[-1]) @ poses[0] @ first.wrist_pose[0]
    return (wrist, joints), (open_wrist, first.joints[0]), jumps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=sorted(SHIPPED_CHECKPOINTS), default="tro",
                        help="tro: updates conditioned on the previous grasp; dgtr: unconditioned one-pass proposals, "
                             "the one nearest the previous grasp kept")
    parser.add_argument("--checkpoint", type=Path, help="default: the model's shipped checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--split", default="test", help="the object split (tune on val, report on test)")
    parser.add_argument("--guidance", type=float, default=FOLLOWING.guidance_strength,
                        help="palm-orientation guidance g_s of the conditioned updates (planner/grasp_models/config.py)")
    parser.add_argument("--condition-t", type=int, default=FOLLOWING.condition_t,
                        help="t*, the noise level the previous grasp is raised to")
    parser.add_argument("--condition-steps", type=int, default=FOLLOWING.condition_steps,
                        help="DDIM steps over the whole schedule for an update (those at or below t* run)")
    parser.add_argument("--refine-steps", type=int, default=FOLLOWING_REFINE.iterations,
                        help="AB-TTA steps per update (planner/grasp_models/config.py FOLLOWING_REFINE)")
    parser.add_argument("--candidates", type=int, default=None,
                        help=f"grasps proposed per update, the best by contacts and penetration kept (default: {CANDIDATES} "
                             f"for tro, one pass ({DGTR_CANDIDATES}) for dgtr)")
    parser.add_argument("--closing-refine-steps", type=int, default=ABTTAConfig().iterations,
                        help="AB-TTA steps of the last update, the grasp the hand closes on: in full, as the first grasp "
                             "(validation: 92.5 %% with 30 for T(R,O) where 10 held 85.0 %%; DGTR 97.5 %% either way)")
    parser.add_argument("--closing-candidates", type=int, default=None,
                        help="grasps proposed by the last update (default: --candidates)")
    parser.add_argument("--keep-target", action="store_true",
                        help="rank the last target, carried with the object, beside each update's proposals")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "closed_loop.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint(args.model, args.checkpoint, args.hand)
    args.candidates = args.candidates or (DGTR_CANDIDATES if args.model == "dgtr" else CANDIDATES)
    sampling = replace(FOLLOWING, guidance_strength=args.guidance, condition_t=args.condition_t,
                       condition_steps=args.condition_steps)
    refine = replace(FOLLOWING_REFINE, iterations=args.refine_steps)
    start = GraspGenerator.from_checkpoint(args.checkpoint)  # the first grasp, from noise
    generator = GraspGenerator.from_checkpoint(args.checkpoint, sampling=sampling, refine=refine)
    closing_refine = replace(refine, iterations=args.closing_refine_steps)
    closing = generator if closing_refine == refine else \
        GraspGenerator.from_checkpoint(args.checkpoint, sampling=sampling, refine=closing_refine)
    closing_candidates = args.closing_candidates or args.candidates
    names = generator.hands[args.hand].joint_names
    motions = {"5 cm/s": ConstantVelocity(steps=args.steps), "perturbation": RandomPerturbation(steps=args.steps)}
    ids = [r.id for r in load_object_set().recipes(args.split)][:args.objects]
    grasps, keys, jumps = [], [], {m: [] for m in motions}
    for i, object_id in enumerate(tqdm(ids, desc="objects")):
        cloud = object_cloud(named_object(object_id), generator.points, np.random.default_rng(i), False)
        for motion, script in motions.items():
            closed, opened, steps = follow(start, generator, closing, cloud, args.hand, script.poses(np.eye(4), seed=i),
                                           seed=100 * i, candidates=args.candidates, closing_candidates=closing_candidates,
                                           keep=args.keep_target)
            jumps[motion] += steps
            for loop, (wrist, joints) in (("closed", closed), ("open", opened)):
                grasps.append(Grasp(object_id, wrist, dict(zip(names, map(float, joints)))))
                keys.append((object_id, motion, loop))
    results = evaluate_grasps(args.hand, grasps, workers=args.workers, progress=True)
    rows = [dict(object=o, motion=m, loop=l, success=bool(r.success), protocol=bool(r.protocol_success),
                 penetration_mm=1e3 * float(r.penetration)) for (o, m, l), r in zip(keys, results)]
    table = {f"{m} {l}": float(np.mean([r["success"] for r in rows if r["motion"] == m and r["loop"] == l]))
             for m in motions for l in ("closed", "open")}
    continuity = {m: dict(palm_deg_median=float(np.median([j[0] for j in js])), palm_deg_p90=float(np.percentile([j[0] for j in js], 90)),
                          wrist_mm_median=float(np.median([j[1] for j in js])), wrist_mm_p90=float(np.percentile([j[1] for j in js], 90)))
                  for m, js in jumps.items()}
    print(f"{'motion':<14} {'closed loop':>11} {'open loop':>9} {'palm jump deg p50/p90':>22} {'wrist jump mm p50/p90':>22}"
          f"   ({len(ids)} {args.split} objects, {args.steps} steps)")
    for m in motions:
        c = continuity[m]
        print(f"{m:<14} {table[f'{m} closed']:>11.1%} {table[f'{m} open']:>9.1%} "
              f"{c['palm_deg_median']:>11.1f} / {c['palm_deg_p90']:<8.1f} {c['wrist_mm_median']:>11.1f} / {c['wrist_mm_p90']:<8.1f}")
    mean_closed = float(np.mean([table[f"{m} closed"] for m in motions]))
    print(f"closed loop averaged over both motions: {mean_closed:.1%}")
    record = provenance(args.checkpoint, model=args.model, hand=args.hand, split=args.split, objects=len(ids), steps=args.steps,
                        sampling=asdict(sampling), refine=asdict(refine), candidates=args.candidates,
                        closing_refine=asdict(closing_refine), closing_candidates=closing_candidates,
                        keep_target=args.keep_target)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(record, table=table, closed_mean=mean_closed, continuity=continuity, grasps=rows), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
