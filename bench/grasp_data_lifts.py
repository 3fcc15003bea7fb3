"""The grasp dataset's lift-valid share: harness-valid training grasps (gravity off, pushes) run by the lift
check (planner/motion/lift_check.py: the object on the table, gravity, the pipeline's executor on the arm, the object
turned 0/90/180/-90 deg until the arm can plan the grasp). Prints per object family the grasps lifted, the
plannable ones and the lifted share of those, and the outcomes; writes JSON and a bar chart PNG.

    python bench/grasp_data_lifts.py [--hand leap] [--split train] [--objects 40] [--per-object 5]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.object_set import named_object  # noqa: E402
from core.robots.description import load_assembly  # noqa: E402
from bench.figures import pyplot, write  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_data.dataset import ObjectGrasps, list_shards  # noqa: E402
from planner.motion.lift_check import LiftCheck  # noqa: E402
from sim_twin.grasp_world import TwinGraspWorlds  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def plot(path: Path, families: dict[str, Counter], title: str) -> None:
    plt = pyplot()

    names = sorted(families)
    outcomes = sorted({o for c in families.values() for o in c})
    fig, ax = plt.subplots(figsize=(8, 4))
    bottom = np.zeros(len(names))
    for outcome in outcomes:
        counts = np.array([families[n][outcome] for n in names], float)
        ax.bar(names, counts, bottom=bottom, label=outcome)
        bottom += counts
    ax.set_ylabel("grasps")
    ax.set_title(title)
    ax.legend(fontsize=8)
    write(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=REPO / "data" / "grasps")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--robot", default="xarm7")
    parser.add_argument("--split", default="train")
    parser.add_argument("--objects", type=int, default=40, help="shards sampled (seeded)")
    parser.add_argument("--per-object", type=int, default=5, help="grasps sampled per shard (seeded)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "grasp_data_lifts.json")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    shards = list_shards(args.data, args.hand, args.split)
    if not shards:
        raise SystemExit(f"no {args.hand} {args.split} shards under {args.data}")
    picked = [shards[i] for i in sorted(rng.choice(len(shards), min(args.objects, len(shards)), replace=False))]
    assembly = load_assembly(args.hand, args.robot)
    check = LiftCheck(assembly, TwinGraspWorlds(assembly))
    rows = []
    for path in tqdm(picked, desc="objects"):
        grasps = ObjectGrasps.load(path)
        shape = named_object(grasps.object_id)
        for k in sorted(rng.choice(len(grasps), min(args.per_object, len(grasps)), replace=False)):
            result = check(shape, grasps.wrist_pose[k].astype(float),
                           dict(zip(grasps.joint_names, map(float, grasps.joints[k]))))
            rows.append(dict(object=grasps.object_id, family=grasps.family, grasp=int(k), outcome=result.outcome,
                             lifted=bool(result.success), reason=result.reason))
    families: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        families[r["family"]][r["outcome"]] += 1
    print(f"{'family':<14} {'grasps':>6} {'lifted':>6} {'plannable':>9} {'lifted of plannable':>19}  outcomes")
    table = []
    for name in sorted(families) + ["all"]:
        c = sum(families.values(), Counter()) if name == "all" else families[name]
        total, plannable = sum(c.values()), sum(c.values()) - c["unplannable"]
        share = c["lifted"] / plannable if plannable else float("nan")
        table.append(dict(family=name, grasps=total, lifted=c["lifted"], plannable=plannable, lifted_of_plannable=share,
                          outcomes=dict(c)))
        print(f"{name:<14} {total:>6} {c['lifted']:>6} {plannable:>9} {share:>19.0%}  {dict(c)}")
    record = provenance(None, data=str(args.data), hand=args.hand, robot=args.robot, split=args.split,
                        objects=len(picked), per_object=args.per_object, seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(record, table=table, grasps=rows), indent=1))
    png = args.out.with_suffix(".png")
    plot(png, families, f"lift check of {len(rows)} {args.hand} {args.split} grasps (harness-valid)")
    print(f"wrote {args.out} and {png}")


if __name__ == "__main__":
    main()
