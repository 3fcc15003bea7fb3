"""Dataset generation: per object, optimise a batch of grasps, refine and
judge each candidate with a validator (the twin's success harness, injected
so that planner/ never imports the simulator), keep the successes with their
metrics, and write the object's shard. Shardable (`shard=(i, n)`) and
resumable (finished objects are skipped)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from core.object_set import ObjectSet
from core.objects import surface_points
from core.robots.hand_model import HandModel
from core.validation import Validator
from planner.grasp_data.dataset import DIRECTIONS, ObjectGrasps, shard_path
from planner.grasp_data.object_field import ObjectField
from planner.grasp_data.synthesis import GraspSynthesizer, SynthesisConfig
from planner.metrics import evaluate_quality


@dataclass(frozen=True)
class ObjectReport:
    object_id: str
    family: str
    candidates: int
    successes: int
    seconds: float
    skipped: bool = False
    error: str = ""
    """Why the object failed (bad mesh, ...); the run goes on with the next one."""


def generate_object(hand: HandModel, hand_name: str, objects: ObjectSet, object_id: str, validate: Validator,
                    config: SynthesisConfig, extra_config: dict | None = None) -> ObjectGrasps:
    start = time.monotonic()
    recipe = objects.recipe(object_id)
    shape = objects.shape(object_id)
    synthesizer = GraspSynthesizer(hand, config)
    result = synthesizer.synthesize(shape, ObjectField(shape, dtype=hand.dtype))
    verdicts = [validate(object_id, result.wrist[b].double().numpy(), result.joints[b].double().numpy())
                for b in range(config.batch)]
    good = [v for v in verdicts if v.success]
    n, links = len(hand.joint_names), len(hand.link_names)
    wrist = np.array([v.wrist_pose for v in good]).reshape(-1, 4, 4)
    joints = np.array([v.joints for v in good]).reshape(-1, n)
    if good:
        poses = hand.link_poses(torch.as_tensor(joints, dtype=hand.dtype), torch.as_tensor(wrist, dtype=hand.dtype))
        link_poses = poses.detach().cpu().numpy().astype(np.float64)
        pts, nrm = surface_points(shape, 2048, seed=0)
        q1 = evaluate_quality(hand, joints, wrist, pts, nrm).q1
    else:
        link_poses, q1 = np.zeros((0, links, 4, 4)), np.zeros(0)
    return ObjectGrasps(
        hand=hand_name, object_id=object_id, split=objects.split_of(object_id), family=recipe.family,
        object_params=recipe.params, table_z=-shape.half_height(), joint_names=list(hand.joint_names),
        link_names=list(hand.link_names), wrist_pose=wrist, joints=joints, link_poses=link_poses,
        q1=np.asarray(q1, dtype=float), penetration=np.array([v.penetration for v in good]),
        squeeze_drift=np.array([v.squeeze_drift for v in good]),
        displacement=np.array([[v.displacement[d] for d in DIRECTIONS] for v in good]).reshape(-1, 6),
        candidates=config.batch, seconds=time.monotonic() - start,
        config={"synthesis": asdict(config), **(extra_config or {})},
    )


def generate(hand: HandModel, hand_name: str, objects: ObjectSet, object_ids: list[str], validate: Validator,
             out: Path, config: SynthesisConfig = SynthesisConfig(), shard: tuple[int, int] = (0, 1),
             extra_config: dict | None = None, round_index: int = 0) -> list[ObjectReport]:
    """Generate shards for `object_ids[shard[0]::shard[1]]` in generation round
    `round_index` (each round another seed, its own shards); finished shards are skipped."""
    index, count = shard
    if not 0 <= index < count:
        raise ValueError(f"shard {index}/{count}: need 0 <= i < n")
    mine = object_ids[index::count]
    reports = []
    bar = tqdm(mine, desc=f"objects {index}/{count}", unit="obj")
    for object_id in bar:
        if is_done(out, hand_name, objects, object_id, round_index):
            reports.append(ObjectReport(object_id, objects.recipe(object_id).family, 0, 0, 0.0, skipped=True))
            continue
        try:
            grasps = generate_object(hand, hand_name, objects, object_id, validate,
                                     object_config(config, object_id, round_index), extra_config)
        except (ValueError, RuntimeError) as exc:  # ObjectError is a ValueError
            reports.append(failed(objects, object_id, exc))
            continue
        reports.append(finished(grasps, out, round_index))
        bar.set_postfix(grasps=sum(r.successes for r in reports), last=f"{len(grasps)}/{grasps.candidates}")
    return reports


def is_done(out: Path, hand_name: str, objects: ObjectSet, object_id: str, round_index: int) -> bool:
    """Resume: an object whose shard of this round is written is done."""
    return shard_path(out, hand_name, objects.split_of(object_id), object_id, round_index).is_file()


def object_config(config: SynthesisConfig, object_id: str, round_index: int) -> SynthesisConfig:
    """Each object and round its own seed, whichever process or machine makes it."""
    return replace(config, seed=config.seed + 1000 * round_index + sum(map(ord, object_id)))


def failed(objects: ObjectSet, object_id: str, exc: Exception) -> ObjectReport:
    tqdm.write(f"{object_id}: skipped: {exc}")
    return ObjectReport(object_id, objects.recipe(object_id).family, 0, 0, 0.0, error=str(exc))


def finished(grasps: ObjectGrasps, out: Path, round_index: int) -> ObjectReport:
    """Writes the object's shard (atomically) and reports it."""
    grasps.save(out, round_index)
    return ObjectReport(grasps.object_id, grasps.family, grasps.candidates, len(grasps), grasps.seconds)
