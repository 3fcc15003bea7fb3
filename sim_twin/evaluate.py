"""Batch grasp evaluation: grasp files in, per-grasp results and a summary out,
one harness process per core.

Grasp file (JSON):

    {"grasps": [{"object": "cylinder",             # named object or mesh path
                 "wrist_pose": [[...4x4...]],       # hand root in the object frame (m)
                 "joints": {"0": 0.1, ...}}, ...]}  # by joint name (rad)

or, per grasp, "link_poses": {"palm_lower": [[...4x4...]], ...} for every link
with geometry (what T(R,O) predicts), turned into wrist + joints by hand IK.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from core.robots.description import load_assembly
from sim_twin.harness import Grasp, GraspHarness, GraspResult, HarnessConfig, RobustConfig, RobustHarness, RobustResult


class GraspFileError(ValueError):
    """A grasp file is missing or malformed; the message says where."""


MAX_IK_ERROR = 0.002  # m: link poses the hand cannot reach are refused, not silently approximated


def load_grasps(path: Path, hand: str = "leap") -> list[Grasp]:
    if not path.is_file():
        raise GraspFileError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GraspFileError(f"{path}: invalid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("grasps"), list):
        raise GraspFileError(f'{path}: expected {{"grasps": [...]}}')
    if not data["grasps"]:
        raise GraspFileError(f"{path}: the file holds no grasps")
    limits = {j.name: (j.lower, j.upper) for j in load_assembly(hand).joints}
    grasps: list[Grasp | None] = []
    by_links: list[tuple[int, dict]] = []
    for i, g in enumerate(data["grasps"]):
        where = f"{path}: grasps[{i}]"
        if isinstance(g, dict) and "link_poses" in g:
            by_links.append((i, g))
            grasps.append(None)
            continue
        try:
            pose = np.asarray(g["wrist_pose"], dtype=float)
            joints = {str(k): float(v) for k, v in g["joints"].items()}
            obj = str(g["object"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise GraspFileError(f"{where}: needs object, wrist_pose (4x4) and joints {{name: rad}} ({exc})") from None
        if pose.shape != (4, 4) or not np.allclose(pose[3], [0, 0, 0, 1]):
            raise GraspFileError(f"{where}.wrist_pose: expected a 4x4 homogeneous transform")
        if not np.isfinite(pose).all() or not all(np.isfinite(v) for v in joints.values()):
            raise GraspFileError(f"{where}: NaN or infinite values")
        if not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-5):
            raise GraspFileError(f"{where}.wrist_pose: rotation part is not orthonormal")
        outside = [f"{n} {v:.3f} (limits {limits[n][0]:.3f} .. {limits[n][1]:.3f})" for n, v in joints.items()
                   if n in limits and not limits[n][0] - 1e-6 <= v <= limits[n][1] + 1e-6]
        if outside:  # the hand cannot take this grasp: evaluating it would judge a different one
            raise GraspFileError(f"{where}.joints: outside the {hand} hand's limits: {', '.join(outside)}")
        grasps.append(Grasp(obj, pose, joints))
    if by_links:
        _solve_link_pose_grasps(path, hand, by_links, grasps)
    return grasps


def _solve_link_pose_grasps(path: Path, hand: str, entries: list[tuple[int, dict]], grasps: list) -> None:
    import torch

    from core.robots.hand_ik import solve_hand_ik
    from core.robots.hand_model import HandModel

    model = HandModel(load_assembly(hand), dtype=torch.float64)
    targets = []
    for i, g in entries:
        links = g["link_poses"]
        missing = [n for n in model.link_names if n not in links]
        if missing or "object" not in g:
            raise GraspFileError(f"{path}: grasps[{i}]: needs object and link_poses for {missing or model.link_names}")
        targets.append([np.asarray(links[n], dtype=float) for n in model.link_names])
    try:
        result = solve_hand_ik(model, torch.as_tensor(np.asarray(targets)))
    except ValueError as exc:
        raise GraspFileError(f"{path}: link_poses: {exc}") from None
    for k, (i, g) in enumerate(entries):
        error = float(result.position_error[k])
        if error > MAX_IK_ERROR:
            raise GraspFileError(f"{path}: grasps[{i}]: link poses unreachable for {hand} (IK residual {error * 1e3:.1f} mm)")
        joints = dict(zip(model.joint_names, result.joints[k].tolist()))
        grasps[i] = Grasp(str(g["object"]), result.wrist[k].numpy(), joints)


def save_grasps(path: Path, grasps: list[Grasp]) -> Path:
    payload = {"grasps": [{"object": g.object, "wrist_pose": np.asarray(g.wrist_pose).tolist(), "joints": g.joints}
                          for g in grasps]}
    path.write_text(json.dumps(payload, indent=1))
    return path


# One harness per worker process, built once by the pool initializer.
_worker: GraspHarness | None = None


def _init_worker(hand: str, config: HarnessConfig) -> None:
    global _worker  # per-process state of the pool worker, not shared
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    _worker = GraspHarness(load_assembly(hand), config)


def _evaluate(grasp: Grasp) -> GraspResult:
    return _worker.evaluate(grasp)


def evaluate_grasps(
    hand: str, grasps: list[Grasp], config: HarnessConfig = HarnessConfig(), workers: int = 1, progress: bool = True
) -> list[GraspResult]:
    """Results in the order of `grasps`; each verdict depends on its grasp alone."""
    bar = tqdm(total=len(grasps), desc="grasps", unit="grasp", disable=not progress)
    if workers <= 1:
        harness = GraspHarness(load_assembly(hand), config)
        results = []
        for g in grasps:
            results.append(harness.evaluate(g))
            bar.update()
    else:
        with ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(hand, config)) as pool:
            results = []
            for result in pool.map(_evaluate, grasps, chunksize=max(1, len(grasps) // (8 * workers))):
                results.append(result)
                bar.update()
    bar.close()
    return results


_robust: RobustHarness | None = None


def _init_robust_worker(hand: str, config: RobustConfig) -> None:
    global _robust  # per-process state of the pool worker, not shared
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    _robust = RobustHarness(load_assembly(hand), config=config)


def _evaluate_robust(job: tuple[int, Grasp]) -> RobustResult:
    return _robust.evaluate(job[1], job[0])


def evaluate_robust(hand: str, grasps: list[Grasp], config: RobustConfig = RobustConfig(), workers: int = 1,
                    progress: bool = True) -> list[RobustResult]:
    """The robust verdict of each grasp (sim_twin.harness.RobustHarness), in the order of `grasps`."""
    jobs = list(enumerate(grasps))
    bar = tqdm(total=len(grasps), desc="robust verdict", unit="grasp", disable=not progress)
    results = []
    if workers <= 1:
        harness = RobustHarness(load_assembly(hand), config=config)
        for index, grasp in jobs:
            results.append(harness.evaluate(grasp, index))
            bar.update()
    else:
        with ProcessPoolExecutor(workers, initializer=_init_robust_worker, initargs=(hand, config)) as pool:
            for result in pool.map(_evaluate_robust, jobs, chunksize=max(1, len(jobs) // (8 * workers))):
                results.append(result)
                bar.update()
    bar.close()
    return results


def write_results(path: Path, grasps: list[Grasp], results: list[GraspResult], lifts: list | None = None) -> Path:
    """lifts: the lift check's LiftResult per grasp (planner/motion/lift_check.py), when it ran."""
    rows = [dict(index=i, object=g.object, **r.to_dict()) for i, (g, r) in enumerate(zip(grasps, results))]
    for row, lift in zip(rows, lifts or []):
        row["lift"] = dict(success=lift.success, outcome=lift.outcome, reason=lift.reason, rise=lift.rise)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"results": rows, "summary": summarize(grasps, results, lifts)}, indent=1))
    return path


def summarize(grasps: list[Grasp], results: list[GraspResult], lifts: list | None = None) -> list[dict]:
    by_object: dict[str, list[int]] = defaultdict(list)
    for i, g in enumerate(grasps):
        by_object[g.object].append(i)
    by_object["all"] = list(range(len(grasps)))
    rows = []
    for name, idx in by_object.items():
        rs = [results[i] for i in idx]
        row = dict(object=name, grasps=len(rs), success_rate=float(np.mean([r.success for r in rs])),
                   protocol_success_rate=float(np.mean([r.protocol_success for r in rs])),
                   mean_penetration=float(np.mean([r.penetration for r in rs])),
                   mean_squeeze_drift=float(np.mean([r.squeeze_drift for r in rs])))
        if lifts is not None:
            row["lift_success_rate"] = float(np.mean([lifts[i].success for i in idx]))
        rows.append(row)
    return rows


def format_summary(summary: list[dict]) -> str:
    lift = "lift_success_rate" in summary[0] if summary else False
    lines = [f"{'object':<20}{'grasps':>7}{'success':>9}{'protocol':>10}{'pen. mm':>9}{'drift mm':>10}"
             + (f"{'lift':>8}" if lift else "")]
    for row in summary:
        lines.append(
            f"{row['object']:<20}{row['grasps']:>7}{row['success_rate']:>9.1%}{row['protocol_success_rate']:>10.1%}"
            f"{row['mean_penetration'] * 1e3:>9.2f}{row['mean_squeeze_drift'] * 1e3:>10.2f}"
            + (f"{row['lift_success_rate']:>8.1%}" if lift else "")
        )
    return "\n".join(lines)


class RefiningValidator:
    """The dataset generator's judge: close the flexing joints onto the object
    (object held fixed, capped drives), then run the harness on the closed grasp.
    Optimiser grasps rarely touch the surface exactly; closing makes the contacts
    real, and the stored grasp is the closed one the harness passed."""

    def __init__(self, hand: str, config: HarnessConfig = HarnessConfig(), close_seconds: float = 0.5):
        self.harness = GraspHarness(load_assembly(hand), config)
        self.close_seconds = close_seconds
        self.flexing = self.harness.model.flexing_joint_names

    def __call__(self, object_id: str, wrist_pose: np.ndarray, joints: np.ndarray):
        from core.validation import Verdict

        names = self.harness.joint_names
        grasp = Grasp(object_id, wrist_pose, dict(zip(names, map(float, joints))))
        closed = self.harness.close_on_object(grasp, self.flexing, seconds=self.close_seconds)
        result = self.harness.evaluate(closed)
        return Verdict(success=result.success, wrist_pose=closed.wrist_pose,
                       joints=np.array([closed.joints[n] for n in names]), penetration=result.penetration,
                       squeeze_drift=result.squeeze_drift, displacement=result.displacement)


class HarnessValidation:
    """Training-time validation: grasps generated for val objects, judged by the harness. `seeds` > 1 pools
    the grasps of that many seeds (seed, seed + 1, ...: the clouds' points and the sampler's noise): the grasps
    of one object pass or fail together, and one seed's 20 x 8 grasps span ~14 points from seed to seed
    (bench/model_selection.py). `robust_trials` > 0 adds each hand's robust verdict ("{hand}_robust");
    `workers` judge in parallel (training waits for validation, so both cores may)."""

    def __init__(self, hands: list[str], objects: int = 10, grasps_per_object: int = 8, seed: int = 0, seeds: int = 1,
                 robust_trials: int = 0, workers: int = 1):
        from core.object_set import load_object_set

        if seeds < 1:
            raise ValueError(f"validation seeds: {seeds}, need at least 1")
        if robust_trials < 0:
            raise ValueError(f"validation robust trials: {robust_trials}, need 0 (off) or more")
        self.hands, self.grasps_per_object, self.seeds = hands, grasps_per_object, range(seed, seed + seeds)
        self.robust_trials, self.workers = robust_trials, workers
        self.object_ids = [r.id for r in load_object_set().recipes("val")][:objects]

    def __call__(self, generator) -> dict[str, float]:
        from core.object_set import named_object
        from core.objects import surface_points

        metrics = {}
        for hand in self.hands:
            grasps: list[Grasp] = []
            for seed in self.seeds:
                for object_id in self.object_ids:
                    cloud = surface_points(named_object(object_id), generator.points, seed=seed)[0]
                    generated = generator.generate(cloud, hand, self.grasps_per_object, seed=seed)
                    grasps += [Grasp(object_id, w, dict(zip(generated.joint_names, map(float, q))))
                               for w, q in zip(generated.wrist_pose, generated.joints)]
            results = evaluate_grasps(hand, grasps, workers=self.workers, progress=False)
            metrics[f"{hand}_success"] = float(np.mean([r.success for r in results]))
            metrics[f"{hand}_penetration_mm"] = float(np.mean([r.penetration for r in results]) * 1e3)
            if self.robust_trials:
                verdicts = evaluate_robust(hand, grasps, RobustConfig(trials=self.robust_trials), self.workers, progress=False)
                metrics[f"{hand}_robust"] = float(np.mean([v.robust for v in verdicts]))
        return metrics
