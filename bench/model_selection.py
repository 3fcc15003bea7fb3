"""What picks a T(R,O) run's best epoch, measured: the training-time validation (sim_twin.evaluate
HarnessValidation: 20 validation objects x 8 grasps, the model alone, the twin's harness) of each checkpoint
under several seeds (the cloud's points and the sampler's noise) and sampling settings, and beside it the
training loss (Eq. 15, the same noise draws for every checkpoint) on train, validation and test grasps.

Two questions a training run's decisions rest on: how far one validation moves with the seed alone (a run
keeps the epoch that validated best), and whether the loss follows success (whether a lower loss, or more
data of the same objects, means better grasps).

    python bench/model_selection.py --checkpoints planner/grasp_models/checkpoints/tro_leap.safetensors \\
        data/checkpoints/tro_leap_ema_cpu_wip/last.safetensors --seeds 0,1,2,3 --steps 20,100

Writes bench/results/model_selection.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from deploy.provenance import provenance  # noqa: E402
from planner.grasp_data.loader import GraspDataset  # noqa: E402
from planner.grasp_models.config import SamplingConfig  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from planner.grasp_models.weights import load_checkpoint  # noqa: E402
from sim_twin.evaluate import HarnessValidation  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
LOSS_GRASPS = 512
"""Grasps per split for the loss (a seeded draw), each under 4 noise draws."""


def split_losses(checkpoint: Path, dataset: Path, hand: str) -> dict[str, float]:
    """Eq. 15 on `LOSS_GRASPS` seeded grasps of each split, whole clouds, the same timesteps and noise for
    every checkpoint."""
    model, _, _ = load_checkpoint(checkpoint)
    model.eval()
    losses = {}
    for split in ("train", "val", "test"):
        data = GraspDataset(dataset, hand, split, model.config.points, seed=0)
        rng = np.random.default_rng(1)
        index = rng.choice(len(data), min(LOSS_GRASPS, len(data)), replace=False)
        noise = torch.Generator().manual_seed(0)
        values = []
        with torch.no_grad():
            for k in range(0, len(index), 64):
                samples = [data.sample(int(i), rng) for i in index[k:k + 64]]
                clouds = torch.as_tensor(np.stack([s.object_points for s in samples]), dtype=torch.float32)
                poses = torch.as_tensor(np.stack([s.link_poses for s in samples]), dtype=torch.float32)
                nodes = model.object_nodes(clouds)
                values += [float(model.loss(nodes, poses, hand, generator=noise)) for _ in range(4)]
        losses[split] = float(np.mean(values))
    return losses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoints", type=Path, nargs="+", required=True)
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--seeds", default="0,1,2,3", help="comma-separated validation seeds")
    parser.add_argument("--steps", default="20", help="comma-separated DDIM step counts (SamplingConfig.steps)")
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument("--grasps", type=int, default=8)
    parser.add_argument("--dataset", type=Path, default=REPO / "data" / "grasps")
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "model_selection.json")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    steps = [int(s) for s in args.steps.split(",")]
    torch.set_num_threads(1)
    rows = []
    jobs = [(c, m, s) for c in args.checkpoints for m in steps for s in seeds]
    generators = {}
    for checkpoint, m, seed in tqdm(jobs, desc="validations", unit="run"):
        key = (checkpoint, m)
        if key not in generators:
            generators[key] = GraspGenerator.from_checkpoint(checkpoint, refine=None,
                                                             sampling=replace(SamplingConfig(), steps=m))
        metrics = HarnessValidation([args.hand], args.objects, args.grasps, seed=seed)(generators[key])
        rows.append(dict(checkpoint=str(checkpoint), steps=m, seed=seed, success=metrics[f"{args.hand}_success"],
                         penetration_mm=metrics[f"{args.hand}_penetration_mm"]))
    report = dict(rows=rows, checkpoints=[])
    print(f"{'checkpoint':<48} {'steps':>5} {'success by seed':<28} {'mean':>6} {'spread':>7} {'pen mm':>6}")
    for checkpoint in args.checkpoints:
        entry = dict(provenance=provenance(checkpoint, hand=args.hand, objects=args.objects, grasps=args.grasps,
                                           seeds=seeds, steps=steps, torch=torch.__version__),
                     loss=split_losses(checkpoint, args.dataset, args.hand), validation={})
        for m in steps:
            mine = [r for r in rows if r["checkpoint"] == str(checkpoint) and r["steps"] == m]
            success = np.array([r["success"] for r in mine])
            entry["validation"][str(m)] = dict(mean=float(success.mean()), min=float(success.min()),
                                               max=float(success.max()), std=float(success.std(ddof=1)) if len(success) > 1 else 0.0,
                                               penetration_mm=float(np.mean([r["penetration_mm"] for r in mine])))
            name = entry["provenance"]["checkpoint"]["path"]
            print(f"{name[-48:]:<48} {m:>5} {' '.join(f'{v:.1%}' for v in success):<28} {success.mean():>6.1%} "
                  f"{success.max() - success.min():>7.1%} {entry['validation'][str(m)]['penetration_mm']:>6.2f}")
        report["checkpoints"].append(entry)
    print(f"\n{'checkpoint':<48} {'loss train':>10} {'val':>8} {'test':>8}")
    for entry in report["checkpoints"]:
        loss = entry["loss"]
        print(f"{entry['provenance']['checkpoint']['path'][-48:]:<48} {loss['train']:>10.4f} {loss['val']:>8.4f} {loss['test']:>8.4f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
