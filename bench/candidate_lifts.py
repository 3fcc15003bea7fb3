"""Which of the pipeline's grasp candidates would have lifted the object, and what in the planner's own view
predicts it.

For each episode log of `bench/pipeline.py --keep-logs DIR`: the first candidate set the grasp node sent
(object frame = the tracked pose of that frame), each candidate run by the lift check (planner/motion/lift_check.py:
gravity, the table, the pipeline's executor) on the true object at the episode's placement, beside features
the planner can compute from what it sees - the grasp node's score, and from the tracked cloud (one view, PCA
normals): Q1, the deepest penetration, the links and fingers in contact, the thumb in contact, the palm's
distance; the motion node's lift prediction (the lift simulated on the solid completed from the cloud,
perception/shape_completion.py), at the twin's friction and at 0.7 of it; and what a known-mesh mode could
predict (the true shape, the grasp 2 mm / 1 deg off where a registration error puts it). Prints per episode the lift-valid share of the candidates and which one each ranking would pick,
then per feature the ROC AUC against the lift outcome (over the candidates the arm can plan).

    python bench/pipeline.py --episodes 24 --keep-logs /tmp/logs
    python bench/candidate_lifts.py --logs /tmp/logs --pipeline bench/results/pipeline.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.object_set import named_object  # noqa: E402
from core.robots.description import load_assembly  # noqa: E402
from core.robots.hand_model import HandModel  # noqa: E402
from deploy.mcap_log import read_log  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from perception.shape_completion import view_hull  # noqa: E402
from planner.metrics import evaluate_quality, grasp_contacts  # noqa: E402
from planner.motion.lift_check import LiftCheck, LiftCheckConfig, LiftPrediction  # noqa: E402
from sim_twin.grasp_world import TwinGraspWorlds  # noqa: E402


def cloud_normals(points: np.ndarray, neighbours: int = 16) -> np.ndarray:
    """Outward unit normals of a one-view object cloud: the smallest principal axis of each point's
    neighbourhood, turned away from the cloud's centroid."""
    tree = cKDTree(points)
    _, idx = tree.query(points, k=min(neighbours, len(points)))
    local = points[idx] - points[idx].mean(1, keepdims=True)
    normals = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]
    flip = np.einsum("ij,ij->i", normals, points - points.mean(0)) < 0
    return np.where(flip[:, None], -normals, normals)


def finger_of_links(assembly) -> dict[str, int]:
    """Hand link -> index of the fingertip (hand config order) on whose chain it lies; palm links absent."""
    tips = list(assembly.hand.config.fingertip_links)
    out = {}
    for joint in assembly.hand.config.joint_names:
        moved = set(assembly.moved_links(joint))
        for k, tip in enumerate(tips):
            if tip in moved:
                out.update({link: k for link in moved})
    return out


def episode_inputs(path: Path):
    """The first candidate set, the track it was made from, the true object pose at that time and the
    camera's position (base frame)."""
    log = read_log(path)
    candidates = log.topic("/grasp/candidates")
    if not candidates:
        return None
    grasps = log.decode(candidates[0])
    track = next(t for t in map(log.decode, log.topic("/object/track")) if t.stamp_ns == grasps.stamp_ns)
    truth = min(map(log.decode, log.topic("/twin/object_truth")), key=lambda m: abs(m.stamp_ns - grasps.stamp_ns))
    camera = next(t.matrix[:3, 3] for t in log.decode(log.topic("/tf")[0]).transforms if "camera" in t.child)
    return grasps, track, truth.transforms[0].matrix, camera


def features(hand: HandModel, fingers: dict[str, int], thumb: int, grasps, cloud: np.ndarray) -> list[dict]:
    normals = cloud_normals(cloud)
    quality = evaluate_quality(hand, grasps.joints, grasps.wrist_poses, cloud, normals)
    tree = cKDTree(cloud)
    rows = []
    for k in range(len(grasps.joints)):
        _, _, links = grasp_contacts(hand, grasps.joints[k], grasps.wrist_poses[k], cloud, normals, return_links=True)
        touching = {fingers.get(hand.link_names[i], -1) for i in links} - {-1}
        palm = grasps.link_poses[k][list(grasps.link_names).index(hand.kinematics.assembly.hand.config.tip_link)]
        rows.append(dict(model_score=float(grasps.scores[k]), q1=float(quality.q1[k]),
                         penetration_mm=1e3 * float(quality.penetration[k]), contact_links=int(len(links)),
                         contact_fingers=len(touching), thumb_contact=int(thumb in touching),
                         palm_distance_mm=1e3 * float(tree.query(palm[:3, 3])[0])))
    return rows


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """P(a lifted candidate scores above a failed one), ties half."""
    pos, neg = score[label], score[~label]
    if not len(pos) or not len(neg):
        return float("nan")
    greater = (pos[:, None] > neg[None]).mean() + 0.5 * (pos[:, None] == neg[None]).mean()
    return float(greater)


FEATURES = ("mesh_lift", "hull_lift", "hull_lift_friction_0.7", "model_score", "q1", "penetration_mm", "contact_links",
            "contact_fingers", "thumb_contact", "palm_distance_mm")
LOWER_IS_BETTER = {"penetration_mm", "palm_distance_mm"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=Path, required=True, help="bench/pipeline.py --keep-logs folder")
    parser.add_argument("--pipeline", type=Path, required=True, help="that run's JSON (objects and placements)")
    parser.add_argument("--robot", default="xarm7")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "candidate_lifts.json")
    args = parser.parse_args()
    pipeline = json.loads(args.pipeline.read_text())
    episodes = {e["episode"]: e for e in pipeline["episodes"]}
    assembly = load_assembly(args.hand, args.robot)
    hand = HandModel(load_assembly(args.hand))
    fingers = finger_of_links(assembly)
    thumb_tip = assembly.hand.config.thumb_tip
    thumb = list(assembly.hand.config.fingertip_links).index(thumb_tip)
    worlds = TwinGraspWorlds(assembly)
    predictors = {"hull_lift": LiftPrediction(assembly, worlds),
                  "hull_lift_friction_0.7": LiftPrediction(assembly, TwinGraspWorlds(assembly, friction=0.7))}
    rows = []
    logs = sorted(args.logs.glob("episode_*.mcap"))
    for path in tqdm(logs, desc="episodes"):
        number = int(path.stem.split("_")[1])
        if number not in episodes:
            continue
        inputs = episode_inputs(path)
        if inputs is None:
            continue
        grasps, track, truth, camera = inputs
        episode = episodes[number]
        shape = named_object(episode["name"])
        check = LiftCheck(assembly, worlds, LiftCheckConfig(place_xy=(episode["x"], episode["y"]), yaws=(episode["yaw"],)))
        in_truth = np.linalg.inv(truth) @ track.pose  # tracked object frame in the true object's frame
        points = np.asarray(track.points, float) @ track.pose[:3, :3].T + track.pose[:3, 3]
        for predictor in predictors.values():
            predictor.set_object(*view_hull(points, camera))
        # a registration 2 mm / 1 deg off: the prediction sees the grasp where the robot believes it is on the
        # object, the execution (the truth check above) where it really is
        rng = np.random.default_rng(number)
        error = np.eye(4)
        turn = np.deg2rad(1.0) * rng.choice([-1.0, 1.0])
        error[:2, :2] = [[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]
        direction = rng.normal(size=3)
        error[:3, 3] = 0.002 * direction / np.linalg.norm(direction)
        believed = error @ in_truth
        for k, row in enumerate(features(hand, fingers, thumb, grasps, np.asarray(track.points, float))):
            joints = dict(zip(grasps.joint_names, grasps.joints[k]))
            result = check(shape, in_truth @ grasps.wrist_poses[k], joints)
            for name, predictor in predictors.items():  # the motion node's lift prediction
                predicted = predictor(track.pose @ grasps.wrist_poses[k], joints)
                row[name] = float(predicted.success) + 0.5 * (predicted.outcome == "dropped")
                row[f"{name}_thumb"] = int(thumb_tip in predicted.lifted_with)
                row[f"{name}_fingers"] = len(predicted.lifted_with)
                row[f"{name}_held_fingers"] = len(predicted.held_with)
                row[f"{name}_pushed_mm"] = 1e3 * predicted.pushed
                row[f"{name}_approach_pushed_mm"] = 1e3 * predicted.approach_pushed
            # the known-mesh mode's prediction: the true shape, the grasp where a registration error puts it
            on_mesh = check(shape, believed @ grasps.wrist_poses[k], joints)
            row["mesh_lift"] = float(on_mesh.success) + 0.5 * (on_mesh.outcome == "dropped")
            rows.append(dict(episode=number, object=episode["name"], candidate=k, outcome=result.outcome, reason=result.reason,
                             rise_m=result.rise, pushed_mm=1e3 * result.pushed,
                             lifted=bool(result.success), pipeline=episode["reason_class"], **row))
        done = [r for r in rows if r["episode"] == number]
        tqdm.write(f"{number:>3} {episode['name']:<18} {episode['reason_class']:<24} lift-valid "
                   f"{sum(r['lifted'] for r in done):>2}/{len(done)}  "
                   + " ".join(sorted({r['outcome'] for r in done})))
    planned = [r for r in rows if r["outcome"] != "unplannable"]
    label = np.array([r["lifted"] for r in planned])
    print(f"\ncandidates: {len(rows)}, plannable {len(planned)}, lifted {int(label.sum())}")
    print(f"{'feature':<18} {'AUC':>5}   (lifted vs not, plannable candidates)")
    aucs = {}
    for name in FEATURES:
        score = np.array([r[name] for r in planned], float) * (-1 if name in LOWER_IS_BETTER else 1)
        aucs[name] = auc(score, label)
        print(f"{name:<18} {aucs[name]:>5.2f}")
    by_episode = {}
    for r in planned:
        by_episode.setdefault(r["episode"], []).append(r)
    picks = {}
    for name in FEATURES:
        sign = -1 if name in LOWER_IS_BETTER else 1
        picks[name] = float(np.mean([max(c, key=lambda r: sign * r[name])["lifted"] for c in by_episode.values()]))
    picks["any"] = float(np.mean([any(r["lifted"] for r in c) for c in by_episode.values()]))
    print("episodes whose top candidate by each feature lifts: "
          + ", ".join(f"{k} {v:.0%}" for k, v in picks.items()))
    print(f"\n{'accept when':<56} {'passed':>6} {'lifted':>7}   (precision; plannable candidates)")
    rules = {}
    for name in predictors:
        for pushed in (None, 50.0, 20.0):
            for with_thumb in (False, True):
                for held in (1, 2):
                    rule = (name + (" & thumb" if with_thumb else "") + (f" & held by {held}+" if held > 1 else "")
                            + (f" & pushed < {pushed:.0f} mm" if pushed else ""))
                    passed = [r for r in planned if r[name] == 1.0 and (r[f"{name}_thumb"] or not with_thumb)
                              and r[f"{name}_held_fingers"] >= held
                              and (pushed is None or r[f"{name}_pushed_mm"] < pushed)]
                    clean = [r for r in passed if r[f"{name}_approach_pushed_mm"] < 10.0]
                    rules[rule + " & approach < 10 mm"] = dict(
                        passed=len(clean), lifted=sum(r["lifted"] for r in clean),
                        precision=float(np.mean([r["lifted"] for r in clean])) if clean else float("nan"))
                    rules[rule] = dict(passed=len(passed), lifted=sum(r["lifted"] for r in passed),
                                       precision=float(np.mean([r["lifted"] for r in passed])) if passed else float("nan"))
                    print(f"{rule:<56} {len(passed):>6} {rules[rule]['lifted']:>7}   {rules[rule]['precision']:.0%}")
    record = provenance(None, logs=str(args.logs), pipeline=str(args.pipeline), robot=args.robot, hand=args.hand)
    record["checkpoint"] = pipeline.get("checkpoint")  # the weights that made the candidates
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(record, candidates=rows, auc=aucs, top_pick_lifts=picks, rules=rules), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
