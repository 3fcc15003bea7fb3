"""Grasp model benchmark on the object set's test objects (never trained on),
judged by the twin's harness: success rate, Q1, penetration, eta_np / eta_tb,
diversity (joint std; delta_t / delta_r / delta_q over the successes of all
objects pooled, and as the paper counts them, over each object's grasps then
averaged over objects), time per grasp and
throughput, for unconditioned sampling, its best 4 by contacts and penetration
on the cloud (DGTR's DGTR*) and, for T(R,O), conditioned sampling; for the
model alone and with AB-TTA refinement, beside the grasp-synthesis
optimiser's cost per validated grasp. Either model (T(R,O) or DGTR: the
checkpoint says which).

    python bench/grasp_models.py --checkpoint planner/grasp_models/checkpoints/tro_leap.safetensors
    python bench/grasp_models.py --checkpoint planner/grasp_models/checkpoints/dgtr_leap.safetensors --out bench/results/grasp_models_dgtr.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
from dataclasses import asdict, fields, replace
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and bench/drivers.py would hide the drivers package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402

from core.object_set import load_object_set  # noqa: E402
from core.object_set import named_object
from core.objects import surface_points  # noqa: E402
from core.poses import pose_from_xyz_rpy  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from perception.shape_completion import completed_points  # noqa: E402
from planner.grasp_data.loader import object_view  # noqa: E402
from planner.grasp_models import model_checkpoint  # noqa: E402
from planner.grasp_models.inference import GraspGenerator, contact_ranking  # noqa: E402
from planner.grasp_models.config import FOLLOWING, ABTTAConfig, SamplingConfig  # noqa: E402
from planner.metrics import MAX_PENETRATION, evaluate_quality, joint_std, occupancy_deltas  # noqa: E402
from sim_twin.evaluate import evaluate_grasps, evaluate_robust  # noqa: E402
from sim_twin.harness import Grasp, RobustConfig  # noqa: E402


def turned_about_palm(poses: np.ndarray, degrees: float, rng: np.random.Generator) -> np.ndarray:
    """The whole hand turned about its palm by `degrees` around a random axis: a perturbed previous grasp."""
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(degrees)).as_matrix()
    centre = np.eye(4)
    centre[:3, 3] = poses[0, :3, 3]
    return centre @ turn @ np.linalg.inv(centre) @ poses


def turned_back(grasps, turn: np.ndarray):
    """Grasps generated for the object seen turned by `turn`, in the object's own frame (for the harness)."""
    back = np.linalg.inv(turn)
    return replace(grasps, wrist_pose=back @ grasps.wrist_pose, link_poses=back @ grasps.link_poses)


TOP = 4
"""DGTR*: the best TOP of each object's grasps by contacts and penetration on its cloud (DGTR's top 4 of 16)."""


def run(checkpoint: Path, hand: str, objects: int, grasps: int, workers: int, big_batch: int,
        refine: ABTTAConfig | None, partial: bool, lift: bool = False, robust: int = 0, complete: str = "none",
        split: str = "test", sampling: SamplingConfig = SamplingConfig(), yaw: bool = False) -> dict:
    generator = GraspGenerator.from_checkpoint(checkpoint, refine=refine, sampling=sampling)
    model = generator.hands[hand]
    ids = [r.id for r in load_object_set().recipes(split)][:objects]
    rng = np.random.default_rng(0)
    modes = ["unconditioned", f"top {TOP} of {grasps}"] + (["conditioned"] if generator.conditioned else [])
    rows, timing = {m: [] for m in modes}, {m: [] for m in modes}
    for i, object_id in enumerate(ids):
        shape = named_object(object_id)
        view_rng = np.random.default_rng(i)
        cloud, viewpoint = object_view(shape, generator.points, view_rng, partial)
        refine_cloud = None
        if complete != "none" and viewpoint is not None:  # the view mirrored behind (perception.shape_completion)
            refine_cloud = completed_points(cloud, viewpoint, table_z=None)
            if complete == "model":
                cloud = refine_cloud[view_rng.choice(len(refine_cloud), generator.points, replace=False)]
        # the tracker's object frame has the base frame's axes: the pipeline's model sees an object at any yaw
        turn = pose_from_xyz_rpy((0, 0, 0), (0, 0, view_rng.uniform(-np.pi, np.pi))) if yaw else np.eye(4)

        def seen(points):
            return None if points is None else points @ turn[:3, :3].T

        free = turned_back(generator.generate(seen(cloud), hand, grasps, seed=1, refine_cloud=seen(refine_cloud)), turn)
        timing["unconditioned"].append(free.seconds)
        rows["unconditioned"].append((object_id, shape, free))
        timing[modes[1]].append(free.seconds)
        rows[modes[1]].append((object_id, shape, free.take(contact_ranking(free, cloud, model)[:TOP])))
        if generator.conditioned:
            cond = [turned_back(generator.generate(seen(cloud), hand, 1, seed=2 + k, refine_cloud=seen(refine_cloud),
                                                   condition=turn @ turned_about_palm(free.link_poses[k], 30.0, rng)), turn)
                    for k in range(min(grasps, 4))]
            timing["conditioned"] += [c.seconds for c in cond]
            rows["conditioned"].append((object_id, shape, cond))
    report = dict(hand=hand, split=split, objects=len(ids), grasps_per_object=grasps,
                  refine=None if refine is None else asdict(refine),
                  partial=partial, complete=complete, yaw=yaw)
    limits = np.stack([model.kinematics.lower.numpy(), model.kinematics.upper.numpy()], 1)
    for mode, entries in rows.items():
        grasp_list, quality, per_object = [], [], []
        for object_id, shape, gen in entries:
            gens = gen if isinstance(gen, list) else [gen]
            wrist = np.concatenate([g.wrist_pose for g in gens])
            joints = np.concatenate([g.joints for g in gens])
            # the paper's occupancy: over each object's own grasps (all of them), then averaged over objects
            per_object.append(occupancy_deltas(wrist[:, :3, 3], wrist[:, :3, :3], joints, joint_limits=limits))
            grasp_list += [Grasp(object_id, w, dict(zip(model.joint_names, map(float, q)))) for w, q in zip(wrist, joints)]
            pts, nrm = surface_points(shape, 2048, seed=0)
            quality.append(evaluate_quality(model, joints, wrist, pts, nrm))
        results = evaluate_grasps(hand, grasp_list, workers=workers, progress=False)
        success = np.array([r.success for r in results])
        lifted = {}
        if lift:  # what execution does with each grasp: the object on the table, gravity, the executor, a hold
            from collections import Counter

            from core.robots.description import load_assembly
            from planner.motion.lift_check import LiftCheck
            from sim_twin.grasp_world import TwinGraspWorlds

            assembly = load_assembly(hand, "xarm7")
            checker = LiftCheck(assembly, TwinGraspWorlds(assembly))
            checks = [checker(named_object(g.object), g.wrist_pose, g.joints) for g in grasp_list]
            plannable = [c.success for c in checks if c.outcome != "unplannable"]
            lifted = dict(lift_success_rate=float(np.mean([c.success for c in checks])),
                          lift_outcomes=dict(Counter(c.outcome for c in checks)),
                          lift_success_of_plannable=float(np.mean(plannable)) if plannable else 0.0,
                          lift_success_of_harness_valid=float(np.mean([c.success for c, ok in zip(checks, success) if ok]))
                          if success.any() else 0.0)
        if robust:  # the plain verdict's grasps again, under perturbed geometry and physics
            verdicts = evaluate_robust(hand, grasp_list, RobustConfig(trials=robust), workers=workers, progress=False)
            lifted["robust_success_rate"] = float(np.mean([v.robust for v in verdicts]))
            lifted["robust_trials_passed"] = float(np.mean([v.passed / v.trials for v in verdicts]))
        joints_all = np.array([[g.joints[n] for n in model.joint_names] for g in grasp_list])
        wrist_all = np.array([g.wrist_pose for g in grasp_list])
        ok = success.astype(bool)
        deltas = occupancy_deltas(wrist_all[ok, :3, 3], wrist_all[ok, :3, :3], joints_all[ok], joint_limits=limits) if ok.any() else {}
        report[mode] = dict(
            grasps=len(grasp_list), success_rate=float(success.mean()),
            q1=float(np.mean(np.concatenate([q.q1 for q in quality]))),
            penetration_mm=float(np.mean(np.concatenate([q.penetration for q in quality])) * 1e3),
            non_penetration_ratio=float(np.mean(np.concatenate([q.penetration for q in quality]) < MAX_PENETRATION)),
            torque_balance_ratio=float(np.mean(np.concatenate([q.q1 for q in quality]) > 0)),
            joint_std=joint_std(joints_all[ok]) if ok.sum() > 1 else 0.0, **deltas,
            **{f"{k}_per_object": float(np.mean([d[k] for d in per_object])) for k in per_object[0]},
            seconds_per_call=float(np.median(timing[mode])), **lifted,
        )
    # throughput at batch 16 and a large batch
    cloud = surface_points(named_object(ids[0]), generator.points, seed=0)[0]
    for batch in (16, big_batch):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        calls = 5 if batch == 16 else 1  # the target's batch: the median of a few calls
        dt = float(np.median([generator.generate(cloud, hand, batch, seed=3 + k).seconds for k in range(calls)]))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before  # KiB, growth only
        report[f"batch_{batch}"] = dict(seconds=dt, grasps_per_second=batch / dt, peak_rss_growth_kib_per_sample=peak / batch)
    synthesis = Path(__file__).parent / "results" / "synthesis.json"
    if synthesis.is_file():
        rows_ = json.loads(synthesis.read_text())["rows"]
        per_hour = next(r["grasps_per_hour"] for r in rows_ if r["family"] == "all")
        report["optimiser_seconds_per_validated_grasp"] = 3600.0 / max(per_hour, 1e-9)
    return report


def config_setting(config: type):
    """A parser of one `FIELD=VALUE` of the dataclass `config` (ABTTAConfig for --refine, SamplingConfig for
    --sampling), the value of the field's own kind (its default's type)."""
    defaults = {f.name: getattr(config(), f.name) for f in fields(config)}

    def parse(text: str) -> tuple[str, object]:
        name, _, value = text.partition("=")
        if name not in defaults or not value:
            raise argparse.ArgumentTypeError(f"{text!r}: expected FIELD=VALUE with FIELD one of {', '.join(defaults)}")
        kind = type(defaults[name])  # int, float or str, as the default is
        try:
            return name, kind(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {name} takes a{'n int' if kind is int else ' number'}") from None

    return parse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--split", default="test", help="the object split (choose settings and models on val, report on test)")
    parser.add_argument("--grasps", type=int, default=16)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--big-batch", type=int, default=128)
    parser.add_argument("--partial", action="store_true", help="each object as one camera sees it (T(R,O)'s partial setting)")
    parser.add_argument("--complete", choices=("none", "refine", "model"), default="none",
                        help="with --partial: the view completed behind it by mirror symmetry (perception.shape_completion) "
                             "for AB-TTA (refine) or for the model and AB-TTA (model)")
    parser.add_argument("--refine", type=config_setting(ABTTAConfig), action="append", default=[], metavar="FIELD=VALUE",
                        help="an AB-TTA setting other than its default, e.g. --refine penetration_margin=0 (the twin "
                             "pipeline's grasp node runs without the clearance margin); repeatable; sweep on --split val")
    parser.add_argument("--following", action="store_true",
                        help="conditioned grasps from the closed loop's sampler (FOLLOWING: g_s 0.2, 6 denoising steps from "
                             "t*) instead of the default one (the pipeline's approach conditioning, g_s 0.5); the "
                             "unconditioned grasps are the same")
    parser.add_argument("--sampling", type=config_setting(SamplingConfig), action="append", default=[],
                        metavar="FIELD=VALUE", help="a sampler setting other than its default (after --following), e.g. "
                                                    "--sampling steps=100; repeatable")
    parser.add_argument("--yaw", action="store_true",
                        help="each object seen turned by a random yaw (as the pipeline's tracker frame sees an object "
                             "placed at any yaw), its grasps turned back for the harness")
    parser.add_argument("--refined-only", action="store_true", help="only the rows with AB-TTA (for settings sweeps)")
    parser.add_argument("--lift", action="store_true",
                        help="also run each grasp through the lift check (planner/motion/lift_check.py: table, gravity, the "
                             "pipeline's executor; a few seconds per grasp)")
    parser.add_argument("--robust", type=int, default=0, metavar="K",
                        help="also the robust verdict: the harness under K perturbations of the grasp (3 mm / 3 deg, "
                             "joints 0.05 rad) and the physics (friction 0.6-1.2, mass x0.5-2); K x the harness's time")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "grasp_models.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    common = (args.checkpoint, args.hand, args.objects, args.grasps, args.workers, args.big_batch)
    refine = replace(ABTTAConfig(), **dict(args.refine))
    sampling = replace(FOLLOWING if args.following else SamplingConfig(), **dict(args.sampling))
    report = {} if args.refined_only else \
        {"model alone": run(*common, None, args.partial, args.lift, args.robust, args.complete, args.split, sampling,
                             args.yaw)}
    report["model + AB-TTA"] = run(*common, refine, args.partial, args.lift, args.robust, args.complete, args.split, sampling,
                                   args.yaw)
    print(f"{'':<16} {'mode':<14} {'success':>8} {'Q1':>6} {'pen mm':>7} {'eta_np':>6} {'eta_tb':>6} {'joint std':>9} "
          f"{'s/call':>7} {'delta t/r/q per object':>22}")
    for name, part in report.items():
        for mode in (m for m, r in part.items() if isinstance(r, dict) and "success_rate" in r):
            r = part[mode]
            print(f"{name:<16} {mode:<14} {r['success_rate']:>8.1%} {r['q1']:>6.3f} {r['penetration_mm']:>7.2f} "
                  f"{r['non_penetration_ratio']:>6.1%} {r['torque_balance_ratio']:>6.1%} "
                  f"{r['joint_std']:>9.3f} {r['seconds_per_call']:>7.3f} "
                  f"{r['delta_t_per_object']:>10.2f} / {r['delta_r_per_object']:.2f} / {r['delta_q_per_object']:.2f}"
                  + (f"  robust {r['robust_success_rate']:.1%}" if "robust_success_rate" in r else "")
                  + (f"  lift {r['lift_success_rate']:.1%} {r['lift_outcomes']}" if "lift_success_rate" in r else ""))
        for key in (k for k in part if k.startswith("batch_")):
            print(f"{name:<16} {key:<14} {part[key]['grasps_per_second']:.1f} grasps/s")
    optimiser = report["model + AB-TTA"].get("optimiser_seconds_per_validated_grasp")
    if optimiser is not None:
        print(f"optimiser: {optimiser:.2f} s per validated grasp")
    report["provenance"] = provenance(args.checkpoint, hand=args.hand, split=args.split, objects=args.objects, grasps=args.grasps,
                                      partial=args.partial, complete=args.complete, refine=asdict(refine), lift=args.lift,
                                      robust=args.robust, sampling=asdict(sampling), yaw=args.yaw,
                                      torch=torch.__version__)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
