"""Depth image -> object point cloud, each step a plain function:

    depth_to_points -> crop -> remove_table -> voxel_downsample -> (robot self-filter)
        -> clusters -> select_target -> remove_outliers -> farthest_point_sample

Points are (N, 3) float64 metres; the base frame is REP-103 (x forward, z up),
the camera's optical frame z forward, x right, y down.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from core.messages import CameraIntrinsics


def depth_to_points(depth_mm: np.ndarray, intrinsics: CameraIntrinsics, base_from_camera: np.ndarray,
                    min_depth: float = 0.1, max_depth: float = 2.0, stride: int = 1) -> np.ndarray:
    """Valid pixels (0 = no reading; NaN, too near, too far dropped) as base-frame points, every
    `stride`-th row and column (at 640x480 and 0.7 m, stride 2 still samples the object every ~4 mm)."""
    depth = np.asarray(depth_mm)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth image is {depth.shape[::-1]}, intrinsics say {intrinsics.width}x{intrinsics.height}")
    z = depth[::stride, ::stride].astype(np.float64) / 1000.0
    valid = np.isfinite(z) & (z >= min_depth) & (z <= max_depth)
    z = z[valid]
    # the ray through each kept pixel, from the pixel grid's 1-D axes (no per-pixel index arrays)
    x = np.broadcast_to((np.arange(0, intrinsics.width, stride) - intrinsics.cx) / intrinsics.fx, valid.shape)[valid] * z
    y = np.broadcast_to(((np.arange(0, intrinsics.height, stride) - intrinsics.cy) / intrinsics.fy)[:, None],
                        valid.shape)[valid] * z
    rotation, origin = base_from_camera[:3, :3], base_from_camera[:3, 3]
    return np.stack([rotation[k, 0] * x + rotation[k, 1] * y + rotation[k, 2] * z + origin[k] for k in range(3)], axis=1)


@dataclass(frozen=True)
class Workspace:
    """Box in the base frame where objects are looked for (m)."""

    lower: tuple[float, float, float] = (0.2, -0.45, -0.02)
    upper: tuple[float, float, float] = (0.85, 0.45, 0.45)


def crop(points: np.ndarray, box: Workspace) -> np.ndarray:
    x, y, z = points.T  # per axis: numpy's all(axis=1) over a 3-wide axis is several times slower
    inside = ((x >= box.lower[0]) & (x <= box.upper[0]) & (y >= box.lower[1]) & (y <= box.upper[1])
              & (z >= box.lower[2]) & (z <= box.upper[2]))
    return points[inside]


def remove_table(points: np.ndarray, distance: float = 0.006, iterations: int = 200, seed: int = 0,
                 max_tilt_deg: float = 15.0, fit_points: int = 3000) -> tuple[np.ndarray, np.ndarray | None]:
    """Points off the dominant roughly-horizontal plane (RANSAC), and the plane (a, b, c, d) or None.

    The plane is fitted to a random `fit_points` of the cloud (the table dominates it; RANSAC's cost
    grows with the points) and then applied to all of them. A plane tilted more than `max_tilt_deg` is
    not the table (it may be a box face): nothing is removed."""
    import open3d as o3d

    if len(points) < 50:
        return points, None
    rng = np.random.default_rng(seed)
    sample = points[rng.choice(len(points), fit_points, replace=False)] if len(points) > fit_points else points
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sample))
    o3d.utility.random.seed(seed)
    plane, inliers = cloud.segment_plane(distance, 3, iterations)
    normal = np.asarray(plane[:3]) / np.linalg.norm(plane[:3])
    if abs(normal[2]) < np.cos(np.radians(max_tilt_deg)):
        return points, None
    plane = np.asarray(plane) / np.linalg.norm(plane[:3]) * (1 if normal[2] > 0 else -1)  # normal up: above > 0
    # RANSAC's plane is its best 3-point guess: refit it to all the cloud's inliers (least squares)
    inliers = points[np.abs(points @ plane[:3] + plane[3]) <= distance]
    if len(inliers) >= 3:
        centre = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
        normal = normal if normal[2] > 0 else -normal
        plane = np.append(normal, -normal @ centre)
    above = points @ plane[:3] + plane[3] > distance
    return points[above], plane


def clusters(points: np.ndarray, eps: float = 0.01, min_points: int = 30) -> list[np.ndarray]:
    """Connected groups of points (DBSCAN), largest first; noise dropped."""
    import open3d as o3d

    if len(points) < min_points:
        return []
    labels = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).cluster_dbscan(eps, min_points))
    groups = [points[labels == k] for k in range(labels.max() + 1)] if labels.size and labels.max() >= 0 else []
    return sorted(groups, key=len, reverse=True)


def select_target(groups: list[np.ndarray], mode: Literal["largest", "nearest"] = "largest",
                  near: np.ndarray | None = None) -> np.ndarray | None:
    """The object to grasp: the largest cluster, or the one whose centroid is nearest `near` (a point in base)."""
    if not groups:
        return None
    if mode == "largest":
        return groups[0]
    if near is None:
        raise ValueError("select_target(mode='nearest') needs a point to be near to")
    return min(groups, key=lambda g: float(np.linalg.norm(g.mean(axis=0) - near)))


def remove_outliers(points: np.ndarray, neighbours: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    import open3d as o3d

    if len(points) <= neighbours:
        return points
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, keep = cloud.remove_statistical_outlier(neighbours, std_ratio)
    return points[np.asarray(keep, dtype=int)]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the mean) per voxel."""
    if len(points) == 0:
        return points
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]  # one integer per cell: a fast 1-D unique
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None]


def farthest_point_sample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n points spread over the cloud (repeats when it has fewer)."""
    if len(points) == 0:
        raise ValueError("cannot sample an empty cloud")
    if len(points) <= n:
        extra = np.random.default_rng(seed).choice(len(points), n - len(points), replace=True)
        return np.concatenate([points, points[extra]])
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = np.random.default_rng(seed).integers(len(points))
    distance = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(distance))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[i]], axis=1))
    return points[chosen]


@dataclass(frozen=True)
class SegmentationConfig:
    workspace: Workspace = Workspace()
    min_depth: float = 0.1
    max_depth: float = 2.0
    table_distance: float = 0.006
    cluster_eps: float = 0.012
    """m; larger than the sampling spacing (pixel_stride x ~2 mm at 0.7 m), smaller than gaps between objects."""
    cluster_min_points: int = 10
    target: Literal["largest", "nearest"] = "largest"
    voxel: float = 0.003
    pixel_stride: int = 2
    """Use every n-th pixel row and column (1 at 320x240)."""


@dataclass(frozen=True)
class Segmentation:
    points: np.ndarray | None
    """The target's points in the base frame, or None."""
    status: str
    """"ok", or why there is no target: empty_depth, nothing_in_workspace, no_object."""
    clusters: int = 0
    table: np.ndarray | None = None
    """The table plane (a, b, c, d) in the base frame, normal up, when this frame found one."""


def segment_object(depth_mm: np.ndarray, intrinsics: CameraIntrinsics, base_from_camera: np.ndarray,
                   config: SegmentationConfig = SegmentationConfig(), near: np.ndarray | None = None,
                   not_robot=None) -> Segmentation:
    """`not_robot`: points -> mask of those that are not the robot (a RobotSelfFilter at the current joints)."""
    points = depth_to_points(depth_mm, intrinsics, base_from_camera, config.min_depth, config.max_depth,
                             config.pixel_stride)
    if len(points) == 0:
        return Segmentation(None, "empty_depth")
    points = crop(points, config.workspace)
    if len(points) < config.cluster_min_points:
        return Segmentation(None, "nothing_in_workspace")
    above, table = remove_table(points, config.table_distance)
    above = voxel_downsample(above, config.voxel)  # after the table is gone: most of the frame is table
    if not_robot is not None and len(above):  # last, on the few points left: the filter costs per point
        above = above[not_robot(above)]
    groups = clusters(above, config.cluster_eps, config.cluster_min_points)
    mode = "nearest" if near is not None else config.target
    target = select_target(groups, mode, near)
    if target is None:
        return Segmentation(None, "no_object", 0, table)
    return Segmentation(remove_outliers(target), "ok", len(groups), table)
