"""On-disk grasp dataset (format version 1) and its loader.

Layout: `ROOT/<hand>/<split>/<object_id>.npz` (generation round 0) and
`<object_id>.r<k>.npz` (round k: more grasps of the same object, another
seed), one shard per object and round, written atomically when finished (so
generation resumes by skipping existing shards). Each shard holds only grasps that passed the success
harness, in the object frame (object at its centroid, resting on a table at
z = table_z, z up; metres, radians):

| key | shape | meaning |
| --- | --- | --- |
| format_version | () | 1 |
| hand, object_id, split, family | () str | |
| object_params | () str | JSON recipe parameters (sizes in metres; scale 1) |
| table_z | () | table height in the object frame |
| joint_names, link_names | (n,), (L,) str | config joint order; links with geometry |
| wrist_pose | (G, 4, 4) | hand root pose |
| joints | (G, n) | joint values |
| link_poses | (G, L, 4, 4) | all link poses (the T(R,O) graph's targets) |
| success | (G,) bool | harness verdict (all true) |
| q1, penetration, squeeze_drift | (G,) | metrics (DGTR Q1, harness penetration, m) |
| displacement | (G, 6) | harness push displacements +x, -x, +y, -y, +z, -z (m) |
| candidates, seconds | () | optimiser candidates tried, wall time for this object |
| config | () str | JSON of the synthesis and harness configs and the seed |
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1
SPLITS_ON_DISK = ("train", "val", "test")
DIRECTIONS = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class ObjectGrasps:
    """All grasps of one object (one shard)."""

    hand: str
    object_id: str
    split: str
    family: str
    object_params: dict
    table_z: float
    joint_names: list[str]
    link_names: list[str]
    wrist_pose: np.ndarray
    joints: np.ndarray
    link_poses: np.ndarray
    q1: np.ndarray
    penetration: np.ndarray
    squeeze_drift: np.ndarray
    displacement: np.ndarray
    candidates: int
    seconds: float
    config: dict

    def __len__(self) -> int:
        return len(self.joints)

    def save(self, root: Path, round_index: int = 0) -> Path:
        path = shard_path(root, self.hand, self.split, self.object_id, round_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
        np.savez_compressed(
            tmp, format_version=FORMAT_VERSION, hand=self.hand, object_id=self.object_id, split=self.split,
            family=self.family, object_params=json.dumps(self.object_params), table_z=self.table_z,
            joint_names=np.array(self.joint_names), link_names=np.array(self.link_names),
            wrist_pose=self.wrist_pose.astype(np.float32), joints=self.joints.astype(np.float32),
            link_poses=self.link_poses.astype(np.float32), success=np.ones(len(self), dtype=bool),
            q1=self.q1.astype(np.float32), penetration=self.penetration.astype(np.float32),
            squeeze_drift=self.squeeze_drift.astype(np.float32), displacement=self.displacement.astype(np.float32),
            candidates=self.candidates, seconds=self.seconds, config=json.dumps(self.config),
        )
        tmp.replace(path)  # atomic: an interrupted run never leaves a half shard
        return path

    @classmethod
    def load(cls, path: Path) -> "ObjectGrasps":
        try:
            data = np.load(path, allow_pickle=False)
            version = int(data["format_version"])
        except Exception as exc:  # zip/npz errors come in many types
            raise DatasetError(f"{path}: unreadable shard ({exc})") from None
        if version != FORMAT_VERSION:
            raise DatasetError(f"{path}: format version {version}, this code reads {FORMAT_VERSION}")
        s = lambda k: str(data[k])  # noqa: E731
        return cls(
            hand=s("hand"), object_id=s("object_id"), split=s("split"), family=s("family"),
            object_params=json.loads(s("object_params")), table_z=float(data["table_z"]),
            joint_names=[str(x) for x in data["joint_names"]], link_names=[str(x) for x in data["link_names"]],
            wrist_pose=data["wrist_pose"], joints=data["joints"], link_poses=data["link_poses"],
            q1=data["q1"], penetration=data["penetration"], squeeze_drift=data["squeeze_drift"],
            displacement=data["displacement"], candidates=int(data["candidates"]), seconds=float(data["seconds"]),
            config=json.loads(s("config")),
        )


class DatasetError(ValueError):
    """A shard is missing, corrupt, or of another format version."""


def shard_path(root: Path, hand: str, split: str, object_id: str, round_index: int = 0) -> Path:
    name = f"{object_id}.npz" if round_index == 0 else f"{object_id}.r{round_index}.npz"
    return Path(root) / hand / split / name


def list_shards(root: Path, hand: str, split: str = "all") -> list[Path]:
    splits = SPLITS_ON_DISK if split == "all" else (split,)
    return sorted(p for s in splits for p in (Path(root) / hand / s).glob("*.npz"))


def load_split(root: Path, hand: str, split: str = "all") -> list[ObjectGrasps]:
    return [ObjectGrasps.load(p) for p in list_shards(root, hand, split)]
