"""Dataset generation across a Ray cluster (`deploy data generate --ray [ADDRESS]`).

One Ray task per object, one CPU each: the task optimises and judges the
object's candidates where Ray puts it and returns its grasps; this process
writes the shards, so the workers need no shared file system and an
interrupted run resumes like a local one (finished shards are skipped).
Seeds are per object and round, so a shard is the same whichever machine
made it. Ray is optional (`pip install ray`): one machine runs shards as
plain processes (`--shard i/n`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from core.object_set import load_object_set
from core.validation import Validator
from planner.grasp_data.dataset import ObjectGrasps
from planner.grasp_data.pipeline import (
    ObjectReport, failed, finished, generate_object, is_done, object_config,
)
from planner.grasp_data.synthesis import SynthesisConfig


def _object_task(hand_name: str, object_id: str, make_validator: Callable[[str], Validator],
                 config: SynthesisConfig, threads: int) -> ObjectGrasps:
    import torch

    from core.robots.description import load_assembly
    from core.robots.hand_model import HandModel

    torch.set_num_threads(threads)
    hand = HandModel(load_assembly(hand_name))
    return generate_object(hand, hand_name, load_object_set(), object_id, make_validator(hand_name), config)


def generate_on_ray(hand_name: str, object_ids: list[str], make_validator: Callable[[str], Validator], out: Path,
                    config: SynthesisConfig = SynthesisConfig(), round_index: int = 0, address: str | None = None,
                    threads: int = 1, init_options: dict | None = None) -> list[ObjectReport]:
    """`make_validator(hand_name)` builds the judge inside each task (the twin's harness: planner/ never
    imports the simulator). `address`: a running cluster ("auto", "ray://head:10001"); None starts a local one."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("the Ray backend needs Ray: pip install ray (or run shards as processes: --shard i/n)") from None
    objects = load_object_set()
    reports = [ObjectReport(i, objects.recipe(i).family, 0, 0, 0.0, skipped=True)
               for i in object_ids if is_done(out, hand_name, objects, i, round_index)]
    todo = [i for i in object_ids if not is_done(out, hand_name, objects, i, round_index)]
    if not todo:
        return reports
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, **(init_options or {}))
    try:
        task = ray.remote(num_cpus=threads)(_object_task)
        pending = {task.remote(hand_name, i, make_validator, object_config(config, i, round_index), threads): i
                   for i in todo}
        with tqdm(total=len(todo), desc="objects on Ray", unit="obj") as bar:
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                object_id = pending.pop(ref)
                try:
                    reports.append(finished(ray.get(ref), out, round_index))
                except (ValueError, RuntimeError, ray.exceptions.RayTaskError) as exc:
                    reports.append(failed(objects, object_id, exc))
                bar.update()
                bar.set_postfix(grasps=sum(r.successes for r in reports))
    finally:
        if started:
            ray.shutdown()
    return reports
