"""The whole pipeline on the twin, episode by episode: twin depth -> perception ->
T(R,O) + AB-TTA (first update conditioned on the approach) -> whole-body IK
ranking -> execution, each node its own OS process, in lockstep (simulated
time: the same episode gives the same verdict on any machine). Objects: the
named cylinder and the object set's 30 test objects (never trained on), in
turn, each placed at random in front of the robot and turned at random about z.

Reports per episode the verdict and its reason, attempts, the simulated time
from the first depth frame to the lift, the wall time it cost, the feasible
share of the first ranking and how far the object rose and stayed up; then the
lift rate and the failure reasons (table, bar chart PNG).

With `--conveyor SPEED` each object rides a conveyor's tray at SPEED m/s across the robot's front (along y,
towards the far side from where it was put), and the graph is the one that follows a moving object
(configs/graphs/twin_tro_conveyor.yaml): T(R,O) Sec. IV-E's constant-velocity case on the whole twin.
With `--nudges` the tray stands still but takes a random nudge every 0.25 s (a shift of up to 1.25 cm in the
table's plane and a turn of up to 30 deg about the vertical, each run smoothly over its 0.25 s; seeded by the
episode), with the same graph: the random-perturbation case as an object on a table can take it.

    python bench/pipeline.py --episodes 50 [--seed 0] [--graph configs/graphs/twin_tro_grasp.yaml] [--model tro|dgtr] [--checkpoint F]
    python bench/pipeline.py --episodes 50 --hand allegro --out bench/results/pipeline_allegro.json
    python bench/pipeline.py --episodes 20 --conveyor 0.05 --out bench/results/pipeline_conveyor.json
    python bench/pipeline.py --episodes 20 --nudges --out bench/results/pipeline_nudges.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import Counter
from dataclasses import replace
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and bench/perception.py would hide the
# perception package that the graph's validation imports
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402

from core.object_set import load_object_set  # noqa: E402
from deploy.episodes import run_episode  # noqa: E402
from deploy.graph import load_graph  # noqa: E402
from deploy.mcap_log import read_log  # noqa: E402
from bench.figures import pyplot, write  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_models import SHIPPED_CHECKPOINTS, model_checkpoint  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PLACEMENT = dict(x=(0.40, 0.60), y=(-0.15, 0.15))
"""Where objects are put (m, base frame); yaw is uniform over the circle."""


NUDGES = dict(nudge_translation=0.0125, nudge_rotation_deg=30.0, nudge_interval=0.25)
"""T(R,O) Sec. IV-E's random perturbation per 0.25 s step, in the table's plane (sim_twin.object_motion.Conveyor)."""


def episode_objects(count: int, seed: int, conveyor: float = 0.0, nudges: bool = False) -> list[dict]:
    """The cylinder, then the test objects in a seeded order, repeated as needed; one placement each (the same
    with and without a conveyor), on a conveyor moving at `conveyor` m/s towards the far side in y, or (with
    `nudges`) on a standing tray that nudges it at random (`NUDGES`, seeded by the episode)."""
    rng = np.random.default_rng(seed)
    test = [r.id for r in load_object_set().recipes("test")]
    names = ["cylinder"] + [str(n) for n in rng.permutation(test)]
    objects = [dict(name=names[k % len(names)], x=float(rng.uniform(*PLACEMENT["x"])),
                    y=float(rng.uniform(*PLACEMENT["y"])), yaw=float(rng.uniform(-np.pi, np.pi))) for k in range(count)]
    if conveyor and nudges:
        raise ValueError("an object rides a conveyor or a nudging tray, not both")
    for k, obj in enumerate(objects):
        if conveyor:
            obj["conveyor"] = dict(velocity=[0.0, -conveyor if obj["y"] > 0 else conveyor])
        elif nudges:
            obj["conveyor"] = dict(velocity=[0.0, 0.0], seed=seed * 1000 + k, **NUDGES)
    return objects


def measure(log_path: Path) -> dict:
    """From an episode's log: how far the object rose by the end (lifted and still held) above where it rested
    when the last lift began (an object an earlier attempt knocked over is lifted from where it lies), the
    simulated time from the first depth frame to the first lift, the feasible share of each ranking, and what the
    lift prediction said of each executed candidate (pushed how far, held by which fingers)."""
    log = read_log(log_path)
    truth = [(t.stamp_ns, t.transforms[0].matrix[2, 3]) for t in map(log.decode, log.topic("/twin/object_truth"))]
    depth = log.topic("/camera/depth")
    events = [log.decode(m) for m in log.topic("/status")]
    first_depth = log.decode(depth[0]).stamp_ns if depth else None
    lifts = [e.stamp_ns for e in events if e.node == "motion" and e.event == "grasp_lift"]
    lift = lifts[0] if lifts else None
    rested = [z for t, z in truth if lifts and t <= lifts[-1]] or [z for _, z in truth[:1]]
    heights = [rested[-1], truth[-1][1]] if truth else []
    rankings, simulated, predicted = Counter(), {}, []
    for e in events:
        if e.node == "motion" and e.event == "grasp_ranking":
            rankings["feasible" if ": score inf:" not in e.message else "infeasible"] += 1
        if e.node == "motion" and e.event == "lift_prediction" and " on the completed solid (" in e.message:
            simulated[" ".join(e.message.split()[:2]).rstrip(":")] = e.message
        if e.node == "motion" and e.event == "grasp_selected":  # what its last simulation said of each attempt
            predicted.append(simulated.get(" ".join(e.message.split()[:2]), "not simulated"))
    return dict(rise_m=float(heights[-1] - heights[0]) if heights else float("nan"),
                depth_to_lift_s=(lift - first_depth) / 1e9 if lift is not None and first_depth is not None else None,
                candidates_ranked=sum(rankings.values()), candidates_feasible=rankings["feasible"],
                attempts_predicted=predicted)


def reason_class(verdict: str, rise_m: float) -> str:
    """The motion node's outcome, checked against the twin's truth: "lifted" only if the object is up."""
    if verdict == "lifted" and not rise_m > 0.05:
        return "lifted (truth: not up)"
    return verdict


def plot_reasons(path: Path, counts: Counter, title: str) -> None:
    plt = pyplot()

    labels = sorted(counts, key=lambda k: (k != "lifted", -counts[k], k))
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.45 * len(labels)))
    bars = ax.barh(labels, [counts[k] for k in labels], color=["tab:green" if k == "lifted" else "tab:red" for k in labels])
    ax.bar_label(bars, padding=3)
    ax.invert_yaxis()
    ax.set_xlabel("episodes")
    ax.set_title(title, fontsize=9)
    write(fig, path, dpi=110)


def report(out: Path, record: dict, rows: list[dict], title: str) -> None:
    """The results so far: JSON beside a bar chart of the outcomes (rewritten after every episode)."""
    lifted = [r["reason_class"] == "lifted" for r in rows]
    to_lift = [r["depth_to_lift_s"] for r in rows if r["reason_class"] == "lifted" and r["depth_to_lift_s"] is not None]
    reasons = Counter(r["reason_class"] for r in rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(record, episodes=rows, lifted=sum(lifted), lifted_rate=float(np.mean(lifted)),
                                   reasons=dict(reasons),
                                   depth_to_lift_s_median=float(np.median(to_lift)) if to_lift else None,
                                   wall_s_median=float(np.median([r["wall_seconds"] for r in rows]))), indent=2))
    plot_reasons(out.with_name(out.stem + "_reasons.png"), reasons,
                 f"{title}, {len(rows)} episodes: {sum(lifted)} lifted and held")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graph", type=Path, help="default: configs/graphs/twin_tro_grasp.yaml, with --conveyor "
                        "twin_tro_conveyor.yaml")
    parser.add_argument("--conveyor", type=float, default=0.0, metavar="SPEED",
                        help="m/s: each object rides a conveyor across the robot's front (0: it rests on the table)")
    parser.add_argument("--nudges", action="store_true",
                        help="each object stands on a tray that nudges it at random (1.25 cm / 30 deg per 0.25 s)")
    parser.add_argument("--hand", help="the hand on the twin (default: the graph's); its approaches and shipped "
                        "weights come with it")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="keep the episodes already in --out, run the rest")
    parser.add_argument("--only", type=lambda v: [int(k) for k in v.split(",")], default=None,
                        help="comma-separated episode numbers: run just these (e.g. an earlier run's failures)")
    parser.add_argument("--known-mesh", action="store_true",
                        help="perception registers each episode's object mesh (the generator sees all of it)")
    parser.add_argument("--model", choices=sorted(SHIPPED_CHECKPOINTS),
                        help="the grasp node's model: tro (T(R,O)) or dgtr (DGTR, unconditioned); default: the graph's")
    parser.add_argument("--checkpoint", type=Path, help="the grasp node's weights (default: the graph's, else the "
                        "model's shipped checkpoint)")
    parser.add_argument("--keep-logs", type=Path, help="keep each episode's MCAP log in this folder")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "pipeline.json")
    args = parser.parse_args()
    if args.graph is None:
        moving = args.conveyor or args.nudges
        args.graph = REPO / "configs" / "graphs" / ("twin_tro_conveyor.yaml" if moving else "twin_tro_grasp.yaml")
    graph = load_graph(args.graph)
    graph = replace(graph, hand=args.hand or graph.hand)
    model = graph.nodes.get("grasps")
    chosen = {k: v for k, v in (("model", args.model), ("checkpoint", args.checkpoint and str(args.checkpoint))) if v}
    if chosen:
        model = replace(model, params={**model.params, **chosen})
        graph = replace(graph, nodes={**graph.nodes, "grasps": model})
    checkpoint = model_checkpoint(model.params.get("model", "tro"), model.params.get("checkpoint"),
                                  model.params.get("hand", graph.hand)) \
        if model is not None and model.cls == "planner.nodes.grasping.GraspModelNode" else None
    record = provenance(checkpoint, graph=str(args.graph), hand=graph.hand, model=model.params.get("model", "tro") if checkpoint else None,
                        episodes=args.episodes, seed=args.seed,
                        placement=PLACEMENT, clock=graph.clock.mode, known_mesh=args.known_mesh, conveyor=args.conveyor,
                        nudges=NUDGES if args.nudges else None)
    title = (f"{args.graph.name}, {graph.hand}{' (known mesh)' if args.known_mesh else ''}"
             f"{f', conveyor {100 * args.conveyor:.0f} cm/s' if args.conveyor else ''}"
             f"{', nudged 1.25 cm / 30 deg per 0.25 s' if args.nudges else ''}, seed {args.seed}")
    rows = json.loads(args.out.read_text())["episodes"] if args.resume and args.out.is_file() else []
    print(f"{'#':>2} {'object':<16} {'x':>5} {'y':>6} {'yaw':>6} {'outcome':<24} {'tries':>5} {'lift s':>6} "
          f"{'wall s':>6} {'feasible':>8} {'rise cm':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        logs = args.keep_logs or Path(tmp)
        logs.mkdir(parents=True, exist_ok=True)
        for k, obj in list(enumerate(episode_objects(args.episodes, args.seed, args.conveyor, args.nudges)))[len(rows):]:
            if args.only is not None and k not in args.only:
                continue
            twin, perception = graph.nodes["twin"], graph.nodes["perception"]
            nodes = {**graph.nodes, "twin": replace(twin, params={**twin.params, "objects": [obj]})}
            if args.known_mesh:
                nodes["perception"] = replace(perception, params={**perception.params, "object_model": obj["name"]})
            log_path = logs / f"episode_{k:03d}.mcap"
            episode = run_episode(replace(graph, nodes=nodes), log_path)
            if episode.result.signal is not None:  # Ctrl-C: the episode was cut short, not a result
                print(f"interrupted in episode {k}: not counted; --resume runs the rest", flush=True)
                break
            row = dict(obj, episode=k, verdict=episode.verdict, reason=episode.reason, attempts=episode.attempts,
                       seconds=episode.seconds, wall_seconds=episode.wall_seconds, graph_ok=episode.result.ok,
                       **measure(log_path))
            row["reason_class"] = reason_class(row["verdict"], row["rise_m"])
            rows.append(row)
            lift = f"{row['depth_to_lift_s']:.1f}" if row["depth_to_lift_s"] is not None else "-"
            print(f"{k:>2} {obj['name']:<16} {obj['x']:>5.2f} {obj['y']:>6.2f} {obj['yaw']:>6.2f} "
                  f"{row['reason_class']:<24} {episode.attempts:>5} {lift:>6} {episode.wall_seconds:>6.0f} "
                  f"{row['candidates_feasible']:>3}/{row['candidates_ranked']:<4} {row['rise_m'] * 100:>7.1f}", flush=True)
            if row["reason_class"] != "lifted":
                print(f"   {episode.verdict}: {episode.reason}", flush=True)
            report(args.out, record, rows, title)
    if not rows:
        return
    lifted = sum(r["reason_class"] == "lifted" for r in rows)
    print(f"lifted and held: {lifted} of {len(rows)} ({lifted / len(rows):.0%}); "
          f"outcomes: {dict(Counter(r['reason_class'] for r in rows))}")
    to_lift = [r["depth_to_lift_s"] for r in rows if r["reason_class"] == "lifted" and r["depth_to_lift_s"] is not None]
    if to_lift:
        print(f"first depth frame to the lift (simulated): median {np.median(to_lift):.1f} s; wall time per episode: "
              f"median {np.median([r['wall_seconds'] for r in rows]):.0f} s")
    print(f"wrote {args.out} and {args.out.with_name(args.out.stem + '_reasons.png')}")


if __name__ == "__main__":
    main()
