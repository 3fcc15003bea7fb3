"""Robust-verdict labels of a dataset's grasps: a sidecar file per shard (`<shard stem>.robust.json`) holding,
for each of the shard's grasps, whether it passes the twin's robust verdict (sim_twin.harness.RobustHarness:
the grasp under K perturbations of pose, joints, friction and mass) and how many of the K trials it held.

The shards hold harness-valid grasps; about half of them are marginal (a few millimetres of geometry flip the
verdict), and a model trained on them learns marginal grasps. Training can keep the robust ones
(`TrainConfig.robust_only`). A label file names the shard's content hash: labels of a shard that changed since
are refused, not silently applied to other grasps. JSON, data only."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.grasp_data.dataset import DatasetError

LABELS_VERSION = 1


@dataclass(frozen=True)
class RobustLabels:
    robust: np.ndarray  # (G,) bool
    passed: np.ndarray  # (G,) int: trials whose protocol held
    trials: int
    config: dict
    """The robust verdict's settings (sim_twin.harness.RobustConfig as a dict)."""
    shard_sha256: str

    def save(self, shard: Path) -> Path:
        path = labels_path(shard)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"version": LABELS_VERSION, "shard_sha256": self.shard_sha256, "trials": self.trials,
                                   "config": self.config, "robust": [bool(v) for v in self.robust],
                                   "passed": [int(v) for v in self.passed]}))
        tmp.replace(path)  # atomic: an interrupted labelling run never leaves half a file
        return path


def labels_path(shard: Path) -> Path:
    return Path(shard).with_name(Path(shard).stem + ".robust.json")


def shard_sha256(shard: Path) -> str:
    return hashlib.sha256(Path(shard).read_bytes()).hexdigest()


def load_robust_labels(shard: Path, grasps: int) -> RobustLabels:
    """The labels of `shard` (which holds `grasps` grasps); DatasetError if missing, corrupt or stale."""
    path = labels_path(shard)
    if not path.is_file():
        raise DatasetError(f"{shard}: no robust labels ({path.name}); label the split with `deploy data robust`")
    try:
        data = json.loads(path.read_text())
        robust, passed = np.array(data["robust"], dtype=bool), np.array(data["passed"], dtype=int)
        version, sha, trials, config = data["version"], data["shard_sha256"], int(data["trials"]), dict(data["config"])
    except (ValueError, KeyError, TypeError) as exc:
        raise DatasetError(f"{path}: unreadable robust labels ({exc})") from None
    if version != LABELS_VERSION:
        raise DatasetError(f"{path}: labels version {version}, this code reads {LABELS_VERSION}")
    if sha != shard_sha256(shard):
        raise DatasetError(f"{path}: labels of another version of {Path(shard).name} (its sha256 changed); relabel it")
    if len(robust) != grasps or len(passed) != grasps:
        raise DatasetError(f"{path}: {len(robust)} labels for a shard of {grasps} grasps")
    return RobustLabels(robust, passed, trials, config, sha)
