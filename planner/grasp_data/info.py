"""`deploy data info`: what a grasp dataset holds, as tables and a histogram PNG."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from planner.grasp_data.dataset import SPLITS_ON_DISK, DatasetError, ObjectGrasps, list_shards
from planner.grasp_data.robust_labels import load_robust_labels
from planner.metrics import joint_std, occupancy_deltas


def _hands(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.is_dir() and list_shards(root, p.name))


def dataset_report(root: Path, hand: str | None = None, png: Path | None = None) -> str:
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no dataset at {root}")
    hands = [hand] if hand else _hands(root)
    if not hands or not any(list_shards(root, h) for h in hands):
        raise FileNotFoundError(f"no grasp shards under {root}" + (f" for hand {hand!r}" if hand else ""))
    lines = [f"dataset {root}"]
    for h in hands:
        paths = list_shards(root, h)
        shards = [ObjectGrasps.load(p) for p in paths]
        labels = [_labels(p, len(s)) for p, s in zip(paths, shards)]
        lines += ["", f"hand {h}: {sum(len(s) for s in shards)} grasps over {_objects(shards)} objects"]
        lines.append(f"  {'split':<7}{'objects':>8}{'grasps':>8}{'candidates':>11}{'pass':>7}")
        for split in SPLITS_ON_DISK:
            part = [s for s in shards if s.split == split]
            if part:
                g, c = sum(len(s) for s in part), sum(s.candidates for s in part)
                lines.append(f"  {split:<7}{_objects(part):>8}{g:>8}{c:>11}{g / max(c, 1):>7.0%}")
        for split in SPLITS_ON_DISK:
            part = [lab for s, lab in zip(shards, labels) if s.split == split and lab is not None]
            if part:
                robust, labelled = sum(int(lab.robust.sum()) for lab in part), sum(len(lab.robust) for lab in part)
                lines.append(f"  robust verdict ({part[0].trials} trials, `deploy data robust`), {split}: {robust} of "
                             f"{labelled} labelled grasps ({robust / max(labelled, 1):.0%}), "
                             f"{len(part)} of {sum(s.split == split for s in shards)} shards labelled")
        by_family = defaultdict(list)
        for s in shards:
            by_family[s.family].append(s)
        lines.append(f"  {'family':<14}{'objects':>8}{'grasps/obj':>11}{'pass':>7}{'Q1':>8}{'pen mm':>8}")
        for family, part in sorted(by_family.items()):
            g, c = sum(len(s) for s in part), sum(s.candidates for s in part)
            q1 = np.concatenate([s.q1 for s in part]) if g else np.zeros(0)
            pen = np.concatenate([s.penetration for s in part]) if g else np.zeros(0)
            lines.append(f"  {family:<14}{_objects(part):>8}{g / _objects(part):>11.1f}{g / max(c, 1):>7.0%}"
                         f"{(q1.mean() if g else 0):>8.3f}{(pen.mean() * 1e3 if g else 0):>8.2f}")
        joints = np.concatenate([s.joints for s in shards])
        if len(joints):
            wrist = np.concatenate([s.wrist_pose for s in shards])
            limits = _joint_limits(h)
            deltas = occupancy_deltas(wrist[:, :3, 3], wrist[:, :3, :3], joints, joint_limits=limits)
            q1 = np.concatenate([s.q1 for s in shards])
            lines.append(f"  diversity: joint std {joint_std(joints):.3f} rad; occupancy delta_t {deltas['delta_t']:.0%}, "
                         f"delta_r {deltas['delta_r']:.0%}, delta_q {deltas['delta_q']:.0%} (16 bins)")
            lines.append(f"  Q1 > 0: {np.mean(q1 > 0):.0%}; mean Q1 {q1.mean():.3f}")
            out = png or root / f"{h}_metrics.png"
            _histograms(shards, joints, out, h)
            lines.append(f"  histograms: {out}")
    return "\n".join(lines)


def _labels(path: Path, grasps: int):
    try:
        return load_robust_labels(path, grasps)
    except DatasetError:  # unlabelled (or stale): not counted
        return None


def _objects(shards: list[ObjectGrasps]) -> int:
    return len({s.object_id for s in shards})  # generation rounds add shards, not objects


def _joint_limits(hand: str) -> np.ndarray:
    from core.robots.config import load_robot_config

    cfg = load_robot_config(hand, "hand")
    return np.array([[j.lower, j.upper] for j in cfg.joints])


def _histograms(shards: list[ObjectGrasps], joints: np.ndarray, path: Path, hand: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q1 = np.concatenate([s.q1 for s in shards])
    pen = np.concatenate([s.penetration for s in shards]) * 1e3
    per_object = defaultdict(int)
    for s in shards:
        per_object[s.object_id] += len(s)
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.2))
    axes[0].hist(list(per_object.values()), bins=20, color="tab:blue")
    axes[0].set(title="grasps per object", xlabel="grasps")
    axes[1].hist(q1, bins=30, color="tab:green")
    axes[1].set(title="Q1 (DGTR)", xlabel="Q1")
    axes[2].hist(pen, bins=30, color="tab:red")
    axes[2].set(title="penetration at start", xlabel="mm")
    axes[3].boxplot(joints, showfliers=False)
    axes[3].set(title="joint values", xlabel="joint (config order)", ylabel="rad")
    fig.suptitle(f"{hand}: {len(q1)} grasps over {_objects(shards)} objects")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
