"""The whole pipeline on the twin, episode by episode: twin depth -> perception ->
T(R,O) + AB-TTA (first update conditioned on the approach) -> whole-body IK
ranking -> execution, each node its own OS process. Objects: the named cylinder
and the object set's test objects (never trained on), placed at random in front
of the robot and turned at random about z. Reports per episode the verdict,
attempts, time to the verdict and how far the object rose and stayed up.

    python bench/pipeline.py --episodes 10 [--graph configs/graphs/twin_tro_grasp.yaml]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and bench/perception.py would hide the
# perception package that the graph's validation imports
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from deploy.graph import load_graph  # noqa: E402
from deploy.mcap_log import read_log  # noqa: E402
from planner.grasp_data.object_set import load_object_set  # noqa: E402
from sim_twin.episodes import run_episode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def episode_objects(count: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    test = [r.id for r in load_object_set().recipes("test")]
    names = ["cylinder"] + [str(n) for n in rng.choice(test, count - 1, replace=False)]
    return [dict(name=n, x=float(rng.uniform(0.45, 0.55)), y=float(rng.uniform(-0.08, 0.08)),
                 yaw=float(rng.uniform(-np.pi, np.pi))) for n in names]


def rise(log_path: Path) -> float:
    """How far the object's centre rose by the end of the run (m): lifted and still held."""
    log = read_log(log_path)
    heights = [log.decode(m).transforms[0].matrix[2, 3] for m in log.topic("/twin/object_truth")]
    return float(heights[-1] - heights[0]) if heights else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graph", type=Path, default=REPO / "configs" / "graphs" / "twin_tro_grasp.yaml")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "pipeline.json")
    args = parser.parse_args()
    graph = load_graph(args.graph)
    rows = []
    print(f"{'#':>2} {'object':<16} {'x':>5} {'y':>6} {'yaw':>6} {'verdict':<18} {'tries':>5} {'s':>6} {'rise cm':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for k, obj in enumerate(episode_objects(args.episodes, args.seed)):
            twin = graph.nodes["twin"]
            trial = replace(graph, nodes={**graph.nodes, "twin": replace(twin, params={**twin.params, "objects": [obj]})})
            log_path = Path(tmp) / f"episode_{k}.mcap"
            episode = run_episode(trial, log_path)
            row = dict(obj, verdict=episode.verdict, attempts=episode.attempts, seconds=episode.seconds,
                       rise_m=rise(log_path), graph_ok=episode.result.ok)
            rows.append(row)
            print(f"{k:>2} {obj['name']:<16} {obj['x']:>5.2f} {obj['y']:>6.2f} {obj['yaw']:>6.2f} {episode.verdict:<18} "
                  f"{episode.attempts:>5} {episode.seconds:>6.1f} {row['rise_m'] * 100:>7.1f}", flush=True)
    lifted = [r["verdict"] == "grasp_done" and r["rise_m"] > 0.05 for r in rows]
    print(f"lifted and held: {sum(lifted)} of {len(rows)} ({np.mean(lifted):.0%})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(graph=str(args.graph), episodes=rows, lifted_rate=float(np.mean(lifted)),
                                        machine=dict(platform=platform.platform(), cpus=os.cpu_count())), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
