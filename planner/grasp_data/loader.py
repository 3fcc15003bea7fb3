"""Training-time access to the grasp dataset: grasps with their object's point
cloud, complete or as a single camera sees it (the T(R,O) partial setting)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.object_set import ObjectSet, load_object_set
from core.objects import surface_points
from planner.grasp_data.dataset import ObjectGrasps, list_shards
from planner.grasp_data.robust_labels import load_robust_labels

DENSE_POINTS = 4096
VIEWS_PER_OBJECT = 32


@dataclass(frozen=True)
class GraspSample:
    object_id: str
    object_points: np.ndarray  # (N, 3) object frame
    wrist_pose: np.ndarray  # (4, 4)
    joints: np.ndarray  # (n,)
    link_poses: np.ndarray  # (L, 4, 4)


def visible_points(points: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """Indices of the points a camera at `viewpoint` sees (hidden point removal, Katz et al. 2007)."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    radius = np.linalg.norm(viewpoint) * 100.0
    _, indices = cloud.hidden_point_removal(viewpoint, radius)
    return np.asarray(indices)


def random_viewpoint(rng: np.random.Generator, distance: float = 0.5, min_elevation_deg: float = 10.0) -> np.ndarray:
    """A camera position on the upper hemisphere around the object (a table hides the rest)."""
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.radians(rng.uniform(min_elevation_deg, 80.0))
    return distance * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def object_cloud(shape, points: int, rng: np.random.Generator, partial: bool) -> np.ndarray:
    """`points` random surface points of an object, whole or as one camera at a random viewpoint on the
    upper hemisphere sees it (the T(R,O) partial setting)."""
    return object_view(shape, points, rng, partial)[0]


def object_view(shape, points: int, rng: np.random.Generator, partial: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """object_cloud's points and the viewpoint they were seen from (None for the whole object)."""
    dense = surface_points(shape, DENSE_POINTS, seed=int(rng.integers(1 << 31)))[0]
    viewpoint = None
    if partial:
        viewpoint = random_viewpoint(rng)
        dense = dense[visible_points(dense, viewpoint)]
    return _subset(dense, points, rng), viewpoint


def _subset(dense: np.ndarray, points: int, rng: np.random.Generator) -> np.ndarray:
    return dense[rng.choice(len(dense), points, replace=len(dense) < points)]


class ObjectClouds:
    """Surface point clouds of the object set's objects: a fresh random subset of `points` surface points
    per draw (T(R,O): 512 random points per iteration), of the whole object or of one camera view of it.
    Views come from fixed random viewpoints, seeded per object, and are cached: hidden-point removal is
    the costly part."""

    def __init__(self, objects: ObjectSet, points: int = 512, seed: int = 0):
        self.objects, self.points, self.seed = objects, points, seed
        self._dense: dict[str, np.ndarray] = {}
        self._views: dict[str, list[np.ndarray]] = {}

    def dense_cloud(self, object_id: str) -> np.ndarray:
        if object_id not in self._dense:
            self._dense[object_id] = surface_points(self.objects.shape(object_id), DENSE_POINTS, seed=0)[0]
        return self._dense[object_id]

    def partial_views(self, object_id: str) -> list[np.ndarray]:
        """Visible-point index sets of the dense cloud."""
        if object_id not in self._views:
            dense = self.dense_cloud(object_id)
            view_rng = np.random.default_rng([self.seed, *map(ord, object_id)])
            self._views[object_id] = [visible_points(dense, random_viewpoint(view_rng)) for _ in range(VIEWS_PER_OBJECT)]
        return self._views[object_id]

    def sample(self, object_id: str, rng: np.random.Generator, partial: bool) -> np.ndarray:
        dense = self.dense_cloud(object_id)
        if partial:
            views = self.partial_views(object_id)
            dense = dense[views[int(rng.integers(len(views)))]]
        return _subset(dense, self.points, rng)


class GraspDataset:
    """Indexable over all grasps of a split; deterministic per (seed, index)."""

    def __init__(self, root: Path, hand: str, split: str, points: int = 512, partial: bool = False,
                 seed: int = 0, objects: ObjectSet | None = None, limit: int = 0, robust_only: bool = False):
        """`limit` > 0 keeps that many of the split's grasps, drawn at random with `seed` from all its
        objects; smaller limits give subsets of larger ones (the sets of a learning curve are nested).
        `robust_only`: only the grasps whose robust-verdict label (planner.grasp_data.robust_labels) passes;
        every shard must be labelled."""
        paths = list_shards(root, hand, split)
        self.shards: list[ObjectGrasps] = [ObjectGrasps.load(p) for p in paths]
        if not self.shards:
            raise FileNotFoundError(f"no {hand} grasps for split {split!r} under {root}")
        self.partial = partial
        self.clouds = ObjectClouds(objects or load_object_set(), points, seed)
        self.seed = seed
        keep = [load_robust_labels(p, len(shard)).robust if robust_only else np.ones(len(shard), dtype=bool)
                for p, shard in zip(paths, self.shards)]
        self._index = [(s, int(g)) for s, k in enumerate(keep) for g in np.flatnonzero(k)]
        if robust_only and not self._index:
            raise ValueError(f"no {hand} {split} grasp passes the robust verdict under {root}")
        if limit:
            if not 0 < limit <= len(self._index):
                raise ValueError(f"limit: {limit} grasps asked for, the {hand} {split} split holds {len(self._index)}")
            keep = np.random.default_rng(seed).permutation(len(self._index))[:limit]
            self._index = [self._index[k] for k in sorted(keep)]

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, i: int) -> GraspSample:
        """Deterministic per (seed, index): evaluation."""
        return self.sample(i, np.random.default_rng((self.seed, i)))

    def sample(self, i: int, rng: np.random.Generator) -> GraspSample:
        """Grasp i with a fresh random cloud from `rng`: training draws new points every time."""
        s, g = self._index[i]
        shard = self.shards[s]
        return GraspSample(shard.object_id, self.clouds.sample(shard.object_id, rng, self.partial),
                           shard.wrist_pose[g], shard.joints[g], shard.link_poses[g])
