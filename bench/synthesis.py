"""Grasp synthesis throughput: validated grasps per hour and the fraction of
optimiser candidates that pass the harness, per object family.

    python bench/synthesis.py                     # fresh run: one train object per family
    python bench/synthesis.py --dataset data/grasps --hand leap --processes 2
                                                  # summarise a production run's shards

In dataset mode, per-object wall times come from the shards; `--processes` says
how many generator processes shared the machine, so the machine's rate is the
per-process rate times that.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from collections import defaultdict
from pathlib import Path

from core.object_generator import FAMILIES
from core.object_set import load_object_set
from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from planner.grasp_data.dataset import load_split
from planner.grasp_data.pipeline import generate
from planner.grasp_data.synthesis import SynthesisConfig
from sim_twin.evaluate import RefiningValidator


def rows_from_shards(root: Path, hand: str, processes: int) -> list[dict]:
    by_family = defaultdict(lambda: dict(objects=0, candidates=0, grasps=0, seconds=0.0))
    seen = set()
    for shard in load_split(root, hand):
        row = by_family[shard.family]
        row["objects"] += shard.object_id not in seen  # rounds add shards, not objects
        seen.add(shard.object_id)
        row["candidates"] += shard.candidates
        row["grasps"] += len(shard)
        row["seconds"] += shard.seconds
    total = dict(objects=0, candidates=0, grasps=0, seconds=0.0)
    for row in by_family.values():
        for k in total:
            total[k] += row[k]
    out = []
    for family, row in sorted(by_family.items()) + [("all", total)]:
        out.append(dict(family=family, **row, pass_rate=row["grasps"] / max(row["candidates"], 1),
                        grasps_per_hour=processes * row["grasps"] / max(row["seconds"], 1e-9) * 3600))
    return out


def fresh_run(hand_name: str, batch: int, iterations: int) -> list[dict]:
    objects = load_object_set()
    ids = [next(r.id for r in objects.recipes("train") if r.family == f) for f in FAMILIES]
    hand = HandModel(load_assembly(hand_name))
    with tempfile.TemporaryDirectory() as tmp:
        generate(hand, hand_name, objects, ids, RefiningValidator(hand_name), Path(tmp),
                 SynthesisConfig(batch=batch, iterations=iterations))
        return rows_from_shards(Path(tmp), hand_name, processes=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--dataset", type=Path, help="summarise these shards instead of a fresh run")
    parser.add_argument("--processes", type=int, default=1, help="generator processes that ran in parallel")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "synthesis.json")
    args = parser.parse_args()
    rows = (rows_from_shards(args.dataset, args.hand, args.processes) if args.dataset
            else fresh_run(args.hand, args.batch, args.iterations))
    print(f"{'family':<14}{'objects':>8}{'candidates':>11}{'grasps':>8}{'pass':>7}{'grasps/h':>10}")
    for r in rows:
        print(f"{r['family']:<14}{r['objects']:>8}{r['candidates']:>11}{r['grasps']:>8}{r['pass_rate']:>7.0%}"
              f"{r['grasps_per_hour']:>10.0f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    machine = dict(platform=platform.platform(), cpus=os.cpu_count(), processes=args.processes)
    args.out.write_text(json.dumps(dict(machine=machine, hand=args.hand, rows=rows,
                                        source=str(args.dataset) if args.dataset else "fresh"), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
