"""The learning curve: validation success of T(R,O) against the number of training grasps, at an equal
number of optimiser steps, before more data is generated. Each size trains its own run (the training
config's recipe, `train_grasps` a nested seeded subset of the LEAP train split) into
data/checkpoints/learning_curve/<hand>_<size>; an interrupted curve resumes where it stopped, finished runs
are not trained again.

    python bench/learning_curve.py --config configs/models/tro_leap_vq_cpu.yaml --sizes 2500,5000,10116 --steps 6000

Writes bench/results/learning_curve.json and .png (validation success, model alone, against steps for each
size, and the best and last validation against the size).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

from core.config_loader import from_dict, load_yaml  # noqa: E402
from bench.figures import pyplot, write  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_models.train import TrainConfig, Trainer  # noqa: E402
from sim_twin.evaluate import HarnessValidation  # noqa: E402

VALIDATIONS = 4
"""Validations per run, evenly over its epochs (the last epoch always)."""


def size_config(base: TrainConfig, size: int, steps: int, root: Path) -> TrainConfig:
    """`base`'s recipe on `size` grasps for about `steps` steps: epochs scaled so every size takes the same
    number of steps, the learning-rate decay at the same fractions of the run."""
    per_epoch = math.ceil(size / base.batch_size)
    epochs = math.ceil(steps / per_epoch)
    decay_every = max(1, round(base.lr_decay_every * epochs / base.epochs))
    return replace(base, train_grasps=size, epochs=epochs, lr_decay_every=decay_every, init_from="",
                   validate_every=max(1, epochs // VALIDATIONS), out=str(root / f"{base.hands[0]}_{size}"))


def validations(run: Path, hand: str) -> list[dict]:
    rows = []
    with (run / "log.csv").open() as f:
        for row in csv.DictReader(f):
            if row["validation"]:
                metrics = json.loads(row["validation"])
                rows.append(dict(epoch=int(row["epoch"]), step=int(row["step"]), success=metrics[f"{hand}_success"],
                                 penetration_mm=metrics[f"{hand}_penetration_mm"]))
    return rows


def finished_steps(run: Path, epochs: int) -> int | None:
    """The steps of a run whose log reaches its last epoch (it is not trained again: the repository keeps
    finished runs' logs and weights, not their trainer states), else None."""
    log = run / "log.csv"
    if not log.is_file():
        return None
    with log.open() as f:
        rows = list(csv.DictReader(f))
    return int(rows[-1]["step"]) if rows and int(rows[-1]["epoch"]) >= epochs else None


def plot(path: Path, curve: list[dict], title: str) -> Path:
    plt = pyplot()

    fig, (steps_ax, size_ax) = plt.subplots(1, 2, figsize=(11, 4.2))
    for run in curve:
        v = run["validations"]
        steps_ax.plot([r["step"] for r in v], [100 * r["success"] for r in v], marker="o", label=f"{run['size']:,} grasps")
    steps_ax.set_xlabel("optimiser steps")
    steps_ax.set_ylabel("validation success, model alone (%)")
    steps_ax.legend()
    sizes = [r["size"] for r in curve]
    size_ax.plot(sizes, [100 * r["last_success"] for r in curve], marker="o", label="last validation")
    size_ax.plot(sizes, [100 * r["best_success"] for r in curve], marker="s", label="best validation")
    size_ax.set_xscale("log")
    size_ax.set_xticks(sizes, [f"{s:,}" for s in sizes])
    size_ax.set_xlabel("training grasps")
    size_ax.legend()
    for ax in (steps_ax, size_ax):
        ax.grid(alpha=0.3)
    return write(fig, path, title)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=Path("configs/models/tro_leap_vq_cpu.yaml"),
                        help="the training recipe every size follows")
    parser.add_argument("--sizes", type=lambda v: [int(x) for x in v.split(",")], default=[2500, 5000, 10116])
    parser.add_argument("--steps", type=int, default=6000, help="optimiser steps per size")
    parser.add_argument("--validation-objects", type=int, default=20)
    parser.add_argument("--root", type=Path, default=Path("data/checkpoints/learning_curve"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "learning_curve.json")
    args = parser.parse_args()
    base = replace(from_dict(TrainConfig, load_yaml(args.config), args.config), validation_objects=args.validation_objects)
    if len(base.hands) != 1:
        raise SystemExit(f"{args.config}: a learning curve is for one hand, the config trains {base.hands}")
    hand = base.hands[0]
    curve = []
    for size in sorted(args.sizes):
        config = size_config(base, size, args.steps, args.root)
        steps = finished_steps(Path(config.out), config.epochs)
        if steps is None:
            validation = HarnessValidation(config.hands, config.validation_objects, config.validation_grasps,
                                           seeds=config.validation_seeds)
            trainer = Trainer(config, validation)
            print(f"{size:,} grasps: {config.epochs} epochs, {trainer.epoch} done -> {config.out}")
            trainer.run()
            steps = trainer.step
        else:
            print(f"{size:,} grasps: {config.epochs} epochs, finished -> {config.out}")
        v = validations(Path(config.out), hand)
        curve.append(dict(size=size, epochs=config.epochs, steps=steps, out=config.out, validations=v,
                          last_success=v[-1]["success"], best_success=max(r["success"] for r in v)))
    print(f"{'grasps':>7} {'steps':>6} {'last':>6} {'best':>6}")
    for run in curve:
        print(f"{run['size']:>7,} {run['steps']:>6} {run['last_success']:>6.1%} {run['best_success']:>6.1%}")
    record = dict(curve=curve, provenance=provenance(None, recipe=str(args.config), train=asdict(base), sizes=args.sizes,
                                                     steps=args.steps, validation_grasps=base.validation_grasps))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2))
    png = plot(args.out.with_suffix(".png"), curve,
               f"T(R,O) {hand}, {args.config.name}, {args.steps} steps per size, {args.validation_objects} val objects x "
               f"{base.validation_grasps}, commit {record['provenance']['commit'][:12]}")
    print(f"wrote {args.out}, {png}")


if __name__ == "__main__":
    main()
