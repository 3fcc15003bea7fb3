"""Global registration of a known object model (its mesh's surface points) to
one camera view of the object: where the mesh is, from no prior guess.

FPFH features and RANSAC over feature matches (open3d), several seeded runs,
each refined by ICP; the run that explains the view best wins: most of the
view's points within `inlier` of the posed model, then the lowest RMSE. A
view sees one side of the object, so the model's share of inliers would
punish the right answer; the view's share does not. Given the surface the
object rests on, a pose that puts the model through it or floating above it
is no answer, however well it explains the view (a box flipped about its
visible face explains that face as well as the right one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ModelRegistrationConfig:
    voxel: float = 0.004
    """m: features and RANSAC on clouds downsampled to this."""
    runs: int = 4
    """Seeded RANSAC runs; the best refined one wins."""
    yaws: int = 8
    """With a support plane: resting hypotheses, each of the model's six axis directions up, at this many
    turns about the plane's normal, standing on the plane under the view's centroid (boxes have faces that
    FPFH cannot tell apart)."""
    ransac_iterations: int = 20000
    inlier: float = 0.004
    """m: a view point this close to the posed model is explained by it."""
    support_tolerance: float = 0.006
    """m: with a support plane, the posed model's lowest point must lie within this of it."""
    seed: int = 0


@dataclass(frozen=True)
class Registration:
    pose: np.ndarray
    """(4, 4) view frame <- model frame."""
    fitness: float
    """Share of the view's points within `inlier` of the posed model."""
    rmse: float


def _cloud(points: np.ndarray, voxel: float):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    cloud = cloud.voxel_down_sample(voxel)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    return cloud


def explained(view: np.ndarray, model: np.ndarray, pose: np.ndarray, inlier: float) -> tuple[float, float]:
    """(share of view points within `inlier` of the posed model, RMSE of those)."""
    from scipy.spatial import cKDTree

    posed = model @ pose[:3, :3].T + pose[:3, 3]
    distance, _ = cKDTree(posed).query(view, distance_upper_bound=inlier)
    ok = np.isfinite(distance)
    return float(ok.mean()), float(np.sqrt(np.mean(distance[ok] ** 2))) if ok.any() else float("inf")


def register_model(model: np.ndarray, view: np.ndarray, support: np.ndarray | None = None,
                   config: ModelRegistrationConfig = ModelRegistrationConfig()) -> Registration:
    """Pose of `model` (N, 3, its own frame) that explains `view` (M, 3, e.g. the base frame); `support`: the
    plane (a, b, c, d) in the view's frame, unit normal up, that the object rests on."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    if len(view) < 10 or len(model) < 10:
        raise ValueError(f"registration needs at least 10 points each, got model {len(model)} and view {len(view)}")
    v = config.voxel
    source, target = _cloud(model, v), _cloud(view, v)
    feature = o3d.geometry.KDTreeSearchParamHybrid(radius=6 * v, max_nn=100)
    f_source, f_target = reg.compute_fpfh_feature(source, feature), reg.compute_fpfh_feature(target, feature)
    starts = []
    for run in range(config.runs):
        o3d.utility.random.seed(config.seed + run)
        starts.append(reg.registration_ransac_based_on_feature_matching(
            source, target, f_source, f_target, True, 2.0 * v, reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(2.0 * v)],
            reg.RANSACConvergenceCriteria(config.ransac_iterations, 0.999)).transformation)
    if support is not None:
        starts += resting_poses(model, view, support, config.yaws)
    best, best_score = None, None
    for pose in starts:
        for distance in (3.0 * v, config.inlier):
            pose = reg.registration_icp(source, target, distance, pose, reg.TransformationEstimationPointToPlane(),
                                        reg.ICPConvergenceCriteria(max_iteration=30)).transformation
        pose = np.asarray(pose)
        fitness, rmse = explained(view, model, pose, config.inlier)
        resting = support is None or abs(_lowest(model, pose, support)) <= config.support_tolerance
        score = (fitness - (0.0 if resting else 1.0), -rmse)
        if best is None or score > best_score:
            best, best_score = Registration(pose, fitness, rmse), score
    return best


def resting_poses(model: np.ndarray, view: np.ndarray, plane: np.ndarray, yaws: int) -> list[np.ndarray]:
    """The model with each of its axes up (along the plane's normal), turned `yaws` ways about it, its lowest
    point on the plane and its centre under the view's centroid."""
    from scipy.spatial.transform import Rotation

    normal = np.asarray(plane[:3], dtype=float)
    to_plane = Rotation.align_vectors([normal], [[0.0, 0.0, 1.0]])[0].as_matrix()  # plane frame z -> normal
    centroid = view.mean(axis=0)
    centre = centroid - (centroid @ normal + plane[3]) * normal  # the centroid's foot on the plane
    poses = []
    for up in np.vstack([np.eye(3), -np.eye(3)]):
        tilt = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up])[0].as_matrix()
        for yaw in np.arange(yaws) * 2 * np.pi / yaws:
            rotation = to_plane @ Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ tilt
            turned = model @ rotation.T
            lift = -(turned @ normal).min()
            pose = np.eye(4)
            pose[:3, :3] = rotation
            pose[:3, 3] = centre + lift * normal - (turned.mean(axis=0) - (turned.mean(axis=0) @ normal) * normal)
            poses.append(pose)
    return poses


def _lowest(model: np.ndarray, pose: np.ndarray, plane: np.ndarray) -> float:
    """Signed height of the posed model's lowest point over the plane (m)."""
    posed = model @ pose[:3, :3].T + pose[:3, 3]
    return float((posed @ plane[:3] + plane[3]).min())
