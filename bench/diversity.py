"""Success against diversity for the T(R,O) sampler's settings, on the validation objects (model selection
never looks at the test objects): DDIM's lambda (the share of DDPM noise each step injects) for
unconditioned sampling, the palm guidance strength g_s for conditioned sampling (each condition an
unconditioned grasp turned 30 deg about its palm, the closed-loop step), each for the model alone and with
AB-TTA. Diversity is T(R,O)'s joint std over all grasps of an object (averaged over objects) and over the
successful ones as the paper reports it; success is the twin harness's.

    python bench/diversity.py --objects 20 --grasps 6 [--checkpoint CKPT] [--hand leap]

Writes bench/results/diversity.json and diversity.png (success vs joint std, one point per setting).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from bench.grasp_models import turned_about_palm  # noqa: E402
from core.object_set import load_object_set, named_object  # noqa: E402
from core.objects import surface_points  # noqa: E402
from bench.figures import pyplot, write  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_models import model_checkpoint  # noqa: E402
from planner.grasp_models.config import ABTTAConfig, SamplingConfig  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from planner.metrics import joint_std  # noqa: E402
from sim_twin.evaluate import evaluate_grasps  # noqa: E402
from sim_twin.harness import Grasp  # noqa: E402

LAMBDAS = (0.0, 0.2, 0.4, 0.7, 1.0)
GUIDANCE = (0.0, 0.25, 0.5, 1.0, 2.0)


def measure(checkpoint: Path, hand: str, ids: list[str], grasps: int, sampling: SamplingConfig,
            refine: ABTTAConfig | None, conditioned: bool, workers: int) -> dict:
    generator = GraspGenerator.from_checkpoint(checkpoint, refine=refine, sampling=sampling)
    names = generator.hands[hand].joint_names
    # the conditions come from the default sampler's unconditioned grasps, the same for every setting
    seed_generator = GraspGenerator.from_checkpoint(checkpoint, refine=None) if conditioned else None
    rng = np.random.default_rng(0)
    per_object, grasp_list = [], []
    for i, object_id in enumerate(ids):
        cloud = surface_points(named_object(object_id), generator.points, seed=i)[0]
        if conditioned:
            starts = seed_generator.generate(cloud, hand, grasps, seed=1).link_poses
            made = [generator.generate(cloud, hand, 1, seed=2 + k, condition=turned_about_palm(s, 30.0, rng))
                    for k, s in enumerate(starts)]
            wrist = np.concatenate([m.wrist_pose for m in made])
            joints = np.concatenate([m.joints for m in made])
        else:
            made = generator.generate(cloud, hand, grasps, seed=1)
            wrist, joints = made.wrist_pose, made.joints
        per_object.append(joints)
        grasp_list += [Grasp(object_id, w, dict(zip(names, map(float, q)))) for w, q in zip(wrist, joints)]
    results = evaluate_grasps(hand, grasp_list, workers=workers, progress=False)
    success = np.array([r.success for r in results]).reshape(len(ids), grasps)
    ok = [q[s] for q, s in zip(per_object, success)]
    successful = np.concatenate(ok)
    return dict(success_rate=float(success.mean()),
                joint_std_all=float(np.mean([joint_std(q) for q in per_object])),
                joint_std_successes=joint_std(successful) if len(successful) > 1 else 0.0,
                joint_std_successes_per_object=float(np.mean([joint_std(q) for q in ok if len(q) > 1] or [0.0])),
                penetration_mm=float(np.mean([r.penetration for r in results]) * 1e3))


def plot(path: Path, rows: list[dict], title: str) -> Path:
    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, mode, key in ((axes[0], "unconditioned", "noise_scale"), (axes[1], "conditioned", "guidance_strength")):
        for refined, marker in ((False, "o"), (True, "s")):
            pts = [r for r in rows if r["mode"] == mode and r["refined"] == refined]
            xs = [r["joint_std_all"] for r in pts]
            ys = [100 * r["success_rate"] for r in pts]
            ax.plot(xs, ys, marker=marker, label="+ AB-TTA" if refined else "model alone")
            for r, x, y in zip(pts, xs, ys):
                ax.annotate(f"{r[key]:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.set_title(f"{mode}: labels are {'lambda' if key == 'noise_scale' else 'g_s'}")
        ax.set_xlabel("joint std over each object's grasps (rad)")
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0].set_ylabel("harness success (%)")
    return write(fig, path, title)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--objects", type=int, default=20, help="validation objects")
    parser.add_argument("--grasps", type=int, default=6, help="per object and setting")
    floats = lambda v: tuple(float(x) for x in v.split(","))  # noqa: E731
    parser.add_argument("--lambdas", type=floats, default=LAMBDAS, help="comma-separated noise scales")
    parser.add_argument("--guidance", type=floats, default=GUIDANCE, help="comma-separated guidance strengths")
    parser.add_argument("--guidance-lambda", type=float, default=SamplingConfig().noise_scale,
                        help="the noise scale of the guidance sweep's conditioned runs")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "diversity.json")
    args = parser.parse_args()
    args.checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    torch.set_num_threads(args.threads)
    ids = [r.id for r in load_object_set().recipes("val")][:args.objects]
    base = SamplingConfig()
    settings = [("unconditioned", replace(base, noise_scale=v)) for v in args.lambdas] + \
               [("conditioned", replace(base, noise_scale=args.guidance_lambda, guidance_strength=v)) for v in args.guidance]
    rows = []
    print(f"{'mode':<14} {'lambda':>6} {'g_s':>5} {'AB-TTA':>6} {'success':>8} {'std all':>8} {'std ok':>7} {'pen mm':>7}")
    for mode, sampling in tqdm(settings, desc="settings", unit="setting"):
        for refine in (None, ABTTAConfig()):
            r = measure(args.checkpoint, args.hand, ids, args.grasps, sampling, refine, mode == "conditioned", args.workers)
            row = dict(mode=mode, refined=refine is not None, noise_scale=sampling.noise_scale,
                       guidance_strength=sampling.guidance_strength, **r)
            rows.append(row)
            tqdm.write(f"{mode:<14} {sampling.noise_scale:>6.2f} {sampling.guidance_strength:>5.2f} "
                       f"{'yes' if refine else 'no':>6} {r['success_rate']:>8.1%} {r['joint_std_all']:>8.3f} "
                       f"{r['joint_std_successes']:>7.3f} {r['penetration_mm']:>7.2f}")
    record = dict(rows=rows, provenance=provenance(args.checkpoint, hand=args.hand, objects=args.objects,
                                                   grasps=args.grasps, split="val", sampling=asdict(base),
                                                   refine=asdict(ABTTAConfig())))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2))
    sha = record["provenance"]["checkpoint"]["sha256"][:12]
    png = plot(args.out.with_suffix(".png"), rows,
               f"{args.checkpoint.name} ({sha}), {args.hand}, {len(ids)} val objects x {args.grasps}, commit "
               f"{record['provenance']['commit'][:12]}")
    print(f"wrote {args.out}, {png}")


if __name__ == "__main__":
    main()
