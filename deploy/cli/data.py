"""deploy CLI: the grasp dataset and the models trained on it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from core.config_loader import ConfigError
from core.robots.description import load_assembly
from deploy.cli.common import DEFAULT_DATASET


def _shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n (e.g. 0/2), got {text!r}") from None
    if not 0 <= index < count:
        raise argparse.ArgumentTypeError(f"shard {text}: need 0 <= i < n")
    return index, count


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: need at least 1")
    return value


def cmd_data_generate(args) -> int:
    import torch

    from core.object_set import load_object_set
    from core.robots.hand_model import HandModel
    from planner.grasp_data.pipeline import generate
    from planner.grasp_data.synthesis import SynthesisConfig
    from sim_twin.evaluate import RefiningValidator

    if args.threads:
        torch.set_num_threads(args.threads)
    objects = load_object_set()
    try:
        ids = [r.id for token in args.objects.split(",")
               for r in (objects.recipes(token) if token in ("train", "val", "test", "all") else [objects.recipe(token)])]
    except KeyError as exc:
        print(f"deploy: error: {exc.args[0]}", file=sys.stderr)
        return 2
    config = SynthesisConfig(batch=args.batch, iterations=args.iterations, seed=args.seed)
    if args.ray is not None:
        from planner.grasp_data.ray_backend import generate_on_ray

        if args.shard != (0, 1):
            print("deploy: error: --ray schedules every object itself; drop --shard", file=sys.stderr)
            return 2
        try:
            reports = generate_on_ray(args.hand, ids, RefiningValidator, args.out, config, args.round,
                                      address=None if args.ray == "local" else args.ray, threads=args.threads or 1)
        except RuntimeError as exc:
            print(f"deploy: error: {exc}", file=sys.stderr)
            return 2
    else:
        hand = HandModel(load_assembly(args.hand))
        reports = generate(hand, args.hand, objects, ids, RefiningValidator(args.hand), args.out, config,
                           shard=args.shard, round_index=args.round)
    done = [r for r in reports if not r.skipped and not r.error]
    for r in reports:
        if r.error:
            print(f"{r.object_id}: failed: {r.error}", file=sys.stderr)
    grasps, candidates = sum(r.successes for r in done), sum(r.candidates for r in done)
    seconds = sum(r.seconds for r in done)
    print(f"{len(done)} objects generated, {len(reports) - len(done)} skipped (already done); "
          f"{grasps} grasps from {candidates} candidates ({grasps / max(candidates, 1):.0%} pass), "
          f"{grasps / max(seconds, 1e-9) * 3600:.0f} validated grasps/hour in this process")
    return 0


def cmd_data_robust(args) -> int:
    from dataclasses import asdict

    import numpy as np
    from tqdm import tqdm

    from planner.grasp_data.dataset import DatasetError, ObjectGrasps, list_shards
    from planner.grasp_data.robust_labels import RobustLabels, load_robust_labels, shard_sha256
    from sim_twin.harness import Grasp, RobustConfig, RobustHarness

    shards = list_shards(args.path, args.hand, args.split)[args.shard[0]::args.shard[1]]
    if not shards:
        print(f"deploy: error: no {args.hand} shards for split {args.split!r} under {args.path}", file=sys.stderr)
        return 2
    todo = []
    for path in shards:
        try:
            grasps = ObjectGrasps.load(path)
        except DatasetError as exc:
            print(f"deploy: error: {exc}", file=sys.stderr)
            return 2
        try:
            done = load_robust_labels(path, len(grasps)).trials == args.trials
        except DatasetError:  # missing or stale: (re)label
            done = False
        if not done:
            todo.append((path, grasps))
    config = RobustConfig(trials=args.trials)
    harness = RobustHarness(load_assembly(args.hand), config=config)
    robust = total = 0
    with tqdm(total=sum(len(g) for _, g in todo), desc=f"robust labels ({len(shards) - len(todo)} shards done)",
              unit="grasp") as bar:
        for path, shard in todo:
            verdicts = []
            for i in range(len(shard)):  # the verdict is seeded by the grasp's index in its shard
                grasp = Grasp(shard.object_id, shard.wrist_pose[i], dict(zip(shard.joint_names, map(float, shard.joints[i]))))
                verdicts.append(harness.evaluate(grasp, i))
                bar.update()
            RobustLabels(np.array([v.robust for v in verdicts]), np.array([v.passed for v in verdicts]), config.trials,
                         asdict(config), shard_sha256(path)).save(path)
            robust, total = robust + sum(v.robust for v in verdicts), total + len(verdicts)
    print(f"{len(todo)} shards labelled, {len(shards) - len(todo)} already were; "
          f"{robust} of {total} grasps robust ({robust / max(total, 1):.0%})")
    return 0


def cmd_data_info(args) -> int:
    from planner.grasp_data.dataset import DatasetError
    from planner.grasp_data.info import dataset_report

    try:
        text = dataset_report(args.path, args.hand, args.png)
    except (DatasetError, FileNotFoundError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


def cmd_train_grasp(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from planner.grasp_models.train import TrainConfig, Trainer

    from sim_twin.evaluate import HarnessValidation

    try:
        config = from_dict(TrainConfig, load_yaml(args.config), args.config)
        validation = HarnessValidation(config.hands, config.validation_objects, config.validation_grasps,
                                       seeds=config.validation_seeds, robust_trials=config.validation_robust_trials,
                                       workers=config.validation_workers)
        trainer = Trainer(config, validation if config.validate_every else None)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    path = trainer.run()
    if trainer.rank == 0:
        print(f"trained {trainer.epoch} epochs ({trainer.step} steps); checkpoint {path}")
    return 0


def cmd_train_dgtr(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from core.object_set import load_object_set
    from planner.grasp_data.dataset import load_split
    from planner.grasp_data.loader import ObjectClouds
    from planner.grasp_models.dgtr_train import DSMTConfig, DSMTTrainer

    try:
        config = from_dict(DSMTConfig, load_yaml(args.config), args.config)
        shards = load_split(Path(config.dataset), config.hand, "train")
        if not shards:
            raise FileNotFoundError(f"no {config.hand} training grasps under {config.dataset}")
        trainer = DSMTTrainer(config, shards, ObjectClouds(load_object_set()))
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    path = trainer.run()
    print(f"trained DGTR {trainer.epoch} epochs (DSMT); checkpoint {path}")
    return 0


def cmd_train_patches(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from planner.grasp_models.pretrain_patches import PatchPretrainConfig, PatchPretrainer

    try:
        trainer = PatchPretrainer(from_dict(PatchPretrainConfig, load_yaml(args.config), args.config))
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    path = trainer.run()
    print(f"pretrained the patch VQ-VAE for {trainer.epoch} epochs; checkpoint {path}")
    return 0


def add_commands(sub) -> None:
    """The `data`, `train` commands."""
    data = sub.add_parser("data", help="grasp dataset generation and inspection")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    gen = data_sub.add_parser("generate", help="optimise, validate in the twin, write shards (resumable)")
    gen.add_argument("--hand", default="leap")
    gen.add_argument("--objects", default="train", help="comma-separated splits (train, val, test, all) and/or object ids")
    gen.add_argument("--out", type=Path, default=DEFAULT_DATASET)
    gen.add_argument("--shard", type=_shard, default=(0, 1), help="i/n: this process takes objects i, i+n, ...")
    gen.add_argument("--batch", type=int, default=64, help="optimiser candidates per object and round")
    gen.add_argument("--iterations", type=int, default=300)
    gen.add_argument("--round", type=int, default=0, help="generation round: more grasps per object, another seed")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--threads", type=int, default=0, help="torch threads (1 when running one process per core)")
    gen.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                     help="one Ray task per object across a cluster (ADDRESS: 'auto', 'ray://head:10001'; "
                          "alone: a local Ray); needs `pip install ray`")
    gen.set_defaults(func=cmd_data_generate)
    robust = data_sub.add_parser("robust", help="label each grasp with the twin's robust verdict (a sidecar file per "
                                                "shard, which TrainConfig.robust_only filters by; resumable)")
    robust.add_argument("path", type=Path, nargs="?", default=DEFAULT_DATASET)
    robust.add_argument("--hand", default="leap")
    robust.add_argument("--split", default="train", choices=("train", "val", "test", "all"))
    robust.add_argument("--trials", type=_positive, default=4, help="perturbed trials per grasp (the bench's --robust 4)")
    robust.add_argument("--shard", type=_shard, default=(0, 1), help="i/n: this process takes shards i, i+n, ...")
    robust.set_defaults(func=cmd_data_robust)
    info = data_sub.add_parser("info", help="grasps per hand, split and object, pass rates, metrics, histogram PNG")
    info.add_argument("path", type=Path, nargs="?", default=DEFAULT_DATASET)
    info.add_argument("--hand", default=None, help="one hand (default: every hand in the dataset)")
    info.add_argument("--png", type=Path, default=None, help="histogram PNG (default: PATH/<hand>_metrics.png)")
    info.set_defaults(func=cmd_data_info)

    train = sub.add_parser("train", help="train models")
    train_sub = train.add_subparsers(dest="train_command", required=True)
    tro = train_sub.add_parser("grasp", help="train the T(R,O) grasp model (resumes from OUT if present)")
    tro.add_argument("--config", type=Path, required=True, help="YAML of TrainConfig fields (configs/models/*.yaml)")
    tro.set_defaults(func=cmd_train_grasp)
    dgtr = train_sub.add_parser("dgtr", help="train the DGTR set-prediction model with DSMT (resumes from OUT if present)")
    dgtr.add_argument("--config", type=Path, required=True, help="YAML of DSMTConfig fields (configs/models/dgtr_*.yaml)")
    dgtr.set_defaults(func=cmd_train_dgtr)
    patches = train_sub.add_parser("patches", help="pretrain the patch VQ-VAE (T(R,O)'s frozen object tokens; resumes)")
    patches.add_argument("--config", type=Path, required=True, help="YAML of PatchPretrainConfig fields")
    patches.set_defaults(func=cmd_train_patches)
