"""Object tracking: one pose per frame by registering the frame's object cloud
to the object's model, the model fused over time.

The object frame is fixed at the first detection: origin at the centroid of
the detected points, axes those of the base frame. Each frame, the model (in
the object frame) is registered to the new cloud (in the base frame) from a
constant-velocity prediction, with one of two back-ends:

- `open3d`: generalized ICP (the default: measured more accurate, see
  docs/benchmarks.md);
- `kiss`: kiss-icp's robust point-to-point registration against a voxel
  hash map of the model (voxel size and thresholds for a 10 cm object, not
  kiss-icp's 100 m defaults).

One view does not constrain every direction of the fit: a cylinder's or a
mug's spin about its axis moves none of its visible surface off itself, and the
fit slides the model round the axis from frame to frame (15-40 deg in 2.4 s on
the twin's conveyor), dragging the object frame's origin - off the axis, at the
first view's centroid - behind the moving object. So each fit's correction of a
prior (the constant-velocity prediction, its turn halved; on the first frame of
a track, the last pose moved by the view centroid's shift, not turned) is kept
direction by direction by how much the view tells of it: the
point-to-plane information of the fit is eigen-decomposed and a direction with
information h keeps h^2 / (h^2 + (ratio h_max)^2) of its correction (a soft
form of Zhang, Kaess and Singh's solution remapping for degenerate
registration). `TrackerConfig.degenerate_ratio` turns it on (the conveyor graph
does); it is off by default, since at rest it cost picks.

Low fitness or a jump larger than physically plausible marks the track lost;
the next frames re-detect (the model is re-registered around the new
detection's centroid) until the fit is good again, or, after `restart_after`
lost frames in a row, the track starts again from the current frame.

With a known model (the object's mesh surface, as T(R,O)'s real-robot runs
tracked a scanned mesh) the first detection is registered globally to it
(perception/model_registration.py), the object frame is the mesh's, the
model is never fused, and the track's points are the whole model: the grasp
generator sees every side of the object, not just the camera's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from perception.cloud import voxel_downsample


PRIOR_TURN = 0.5
"""Share of the last frame's turn the prior carries on (see `ObjectTracker._prior`)."""

POSE_GRID = 1e-7
"""m (and rotation-matrix units): the grid the tracked pose is snapped to, far below the tracker's accuracy."""


def snapped_pose(pose: np.ndarray, grid: float = POSE_GRID) -> np.ndarray:
    """The pose on a fine grid, its rotation re-orthonormalised. ICP's result differs in its last bits from run
    to run on the same input (1e-16 to 1e-13 here: sums in another order), and a grasp's contact physics
    turns such noise in the plan into millimetres, so the same episode would not give the same verdict; on
    the grid, the noise is gone except in the rare case that it straddles a grid line."""
    out = np.eye(4)
    out[:3, 3] = np.round(pose[:3, 3] / grid) * grid
    u, _, vt = np.linalg.svd(np.round(pose[:3, :3] / grid) * grid)
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return out


@dataclass(frozen=True)
class TrackerConfig:
    backend: Literal["open3d", "kiss"] = "open3d"
    estimation: Literal["point_to_plane", "point_to_point", "generalized"] = "generalized"
    """open3d's error metric. Generalized ICP: a box seen from one side has faces edge-on to the camera, and
    point-to-plane slides along them (~1 cm here); GICP held 2-3 mm on the same sequence."""
    max_correspondence: float = 0.01
    """m: ICP pairs farther apart are ignored."""
    min_fitness: float = 0.5
    """Share of the model's points with a partner in the frame for a good fit."""
    max_jump: float = 0.05
    """m per frame: a larger translation than this is a wrong match, not motion."""
    max_jump_deg: float = 45.0
    model_voxel: float = 0.003
    max_model_points: int = 1000
    """A random subset beyond this: GICP time grows with the model (4000 was slower and less accurate)."""
    fuse: bool = True
    """Add each well-registered frame to the model (it grows to the object's unseen sides as it turns)."""
    restart_after: int = 5
    """Frames lost in a row after which the model is dropped and the track starts again from the frame (a new
    object frame: the object fell over, or the model learnt the hand): re-detection around the centroid fits
    a model of a standing object to the same object lying down no better the tenth time."""
    iterations: int = 30
    degenerate_ratio: float = 0.0
    """A direction of the fit whose point-to-plane information is this share of the best-constrained one's keeps
    half its correction of the prior (see the module's docstring); 0: the fit as it is. For a moving object
    (the conveyor graph sets 0.01): on the twin's conveyor it lifted 16 of 20 where the plain fit lifted 13,
    but at rest it lifted 17 of the first 20 placements where the plain fit lifted 19 (the prior carries
    the last frame's velocity on, and in a direction the view hardly fixes the fit's noise then persists as
    a slow drift), so it is off by default."""


@dataclass(frozen=True)
class TrackResult:
    state: Literal["tracking", "lost", "redetected", "initialised", "no_object"]
    pose: np.ndarray | None
    """base <- object (4x4)."""
    fitness: float
    inlier_rmse: float
    object_points: np.ndarray | None
    """The frame's object points in the object frame."""
    detail: str = ""
    """e.g. "touching_objects": the segmented cluster was larger than the object; only points near it were used."""


def _so3_angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


class ObjectTracker:
    def __init__(self, config: TrackerConfig = TrackerConfig(), known_model: np.ndarray | None = None):
        """known_model: (N, 3) points on the object's surface in its own frame, or None to build the model
        from the views."""
        self.config = config
        self.known_model = None if known_model is None else np.asarray(known_model, dtype=float)
        self.model: np.ndarray | None = None
        self.pose: np.ndarray | None = None
        self._velocity = np.eye(4)  # last frame-to-frame motion, for the prediction
        self._moving = False  # whether _velocity was measured (two good frames in a row)
        self._view_centre: np.ndarray | None = None  # the last good frame's centroid
        self.lost = False
        self._lost_frames = 0

    def reset(self) -> None:
        self.model, self.pose, self._velocity, self.lost, self._lost_frames = None, None, np.eye(4), False, 0
        self._moving, self._view_centre = False, None

    def _prior(self, points: np.ndarray) -> np.ndarray:
        """Once a velocity is known, the constant-velocity prediction of the origin with the last turn halved
        (a fit's small slips round a direction the view does not fix would otherwise build up into a spin
        the prior carries on); before that, the last pose, not turned, moved by the shift of the view's
        centroid since the last good frame."""
        if not self._moving:
            prior = self.pose.copy()
            if self._view_centre is not None:
                prior[:3, 3] += points.mean(axis=0) - self._view_centre
            return prior
        from scipy.spatial.transform import Rotation

        prior = self._velocity @ self.pose
        half_turn = Rotation.from_matrix(self._velocity[:3, :3]).as_rotvec() * PRIOR_TURN
        prior[:3, :3] = Rotation.from_rotvec(half_turn).as_matrix() @ self.pose[:3, :3]
        return prior

    def _register(self, scene: np.ndarray, initial: np.ndarray,
                  prior: np.ndarray | None = None) -> tuple[np.ndarray, tuple[float, float]]:
        """base <- object (weighed against `prior` where the view leaves it free, then snapped: `snapped_pose`),
        (fitness, inlier RMSE)."""
        pose = (self._register_open3d if self.config.backend == "open3d" else self._register_kiss)(scene, initial)
        if prior is not None:
            pose = self._weighed(pose, prior, scene)
        pose = snapped_pose(pose)
        return pose, self._fitness(scene, pose)

    def _weighed(self, pose: np.ndarray, prior: np.ndarray, scene: np.ndarray) -> np.ndarray:
        """The fit's correction of `prior`, each eigen-direction of its point-to-plane information kept by
        h^2 / (h^2 + (ratio h_max)^2). Coordinates: the origin's shift (m) and the turn about the origin
        scaled by the model's radius (m of arc), so that both weigh alike."""
        import open3d as o3d
        from scipy.spatial import cKDTree
        from scipy.spatial.transform import Rotation

        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene))
        target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=20))
        normals = np.asarray(target.normals)
        posed = self.model @ pose[:3, :3].T + pose[:3, 3]
        distance, partner = cKDTree(scene).query(posed, distance_upper_bound=self.config.max_correspondence)
        found = np.isfinite(distance)
        if found.sum() < 6:
            return pose
        radius = float(np.linalg.norm(self.model - self.model.mean(axis=0), axis=1).max())
        points, n = scene[partner[found]], normals[partner[found]]
        jacobian = np.hstack([n, np.cross(points - prior[:3, 3], n) / radius])  # d residual / d (shift, arc)
        information, directions = np.linalg.eigh(jacobian.T @ jacobian)
        information = information.clip(min=0)
        floor = self.config.degenerate_ratio * information.max()
        kept = information**2 / (information**2 + floor**2)
        turn = Rotation.from_matrix(pose[:3, :3] @ prior[:3, :3].T).as_rotvec()
        correction = directions @ (kept * (directions.T @ np.concatenate([pose[:3, 3] - prior[:3, 3], radius * turn])))
        out = np.eye(4)
        out[:3, :3] = Rotation.from_rotvec(correction[3:] / radius).as_matrix() @ prior[:3, :3]
        out[:3, 3] = prior[:3, 3] + correction[:3]
        return out

    def _register_open3d(self, scene: np.ndarray, initial: np.ndarray):
        import open3d as o3d

        reg = o3d.pipelines.registration
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.model))
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene))
        criteria = reg.ICPConvergenceCriteria(max_iteration=self.config.iterations)
        if self.config.estimation == "generalized":
            result = reg.registration_generalized_icp(source, target, self.config.max_correspondence, initial,
                                                      reg.TransformationEstimationForGeneralizedICP(), criteria)
        elif self.config.estimation == "point_to_point":
            result = reg.registration_icp(source, target, self.config.max_correspondence, initial,
                                          reg.TransformationEstimationPointToPoint(), criteria)
        else:
            target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=20))
            result = reg.registration_icp(source, target, self.config.max_correspondence, initial,
                                          reg.TransformationEstimationPointToPlane(), criteria)
        return np.asarray(result.transformation)

    def _register_kiss(self, scene: np.ndarray, initial: np.ndarray):
        from kiss_icp.mapping import VoxelHashMap
        from kiss_icp.registration import Registration

        voxel = self.config.model_voxel
        model_map = VoxelHashMap(voxel_size=voxel, max_distance=1.0, max_points_per_voxel=20)
        model_map.add_points(self.model)
        registration = Registration(max_num_iterations=self.config.iterations, convergence_criterion=1e-5,
                                    max_num_threads=1)
        # kiss-icp aligns the frame's points to the map: it returns object <- base
        object_from_base = registration.align_points_to_map(
            scene, model_map, np.linalg.inv(initial), self.config.max_correspondence, self.config.max_correspondence / 3)
        return np.linalg.inv(object_from_base)

    def _fitness(self, scene: np.ndarray, pose: np.ndarray) -> tuple[float, float]:
        """(share of the frame's points within max_correspondence of the posed model, RMSE of those).

        Frame -> model, not model -> frame: the fused model is bigger than any one view of it."""
        from scipy.spatial import cKDTree

        model_in_base = self.model @ pose[:3, :3].T + pose[:3, 3]
        distance, _ = cKDTree(model_in_base).query(scene, distance_upper_bound=self.config.max_correspondence)
        inliers = np.isfinite(distance)
        rmse = float(np.sqrt(np.mean(distance[inliers] ** 2))) if inliers.any() else float("inf")
        return float(inliers.mean()), rmse

    def _near_prediction(self, points: np.ndarray) -> tuple[np.ndarray, str]:
        """A cluster much larger than the object (another object touching it, merged by the clustering) is cut
        down to the points within the object's radius (+2 cm) of where the object is predicted to be."""
        radius = float(np.linalg.norm(self.model - self.model.mean(axis=0), axis=1).max())
        extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
        if extent <= 2.0 * radius * 1.5:
            return points, ""
        predicted = self._velocity @ self.pose
        centre = self.model.mean(axis=0) @ predicted[:3, :3].T + predicted[:3, 3]
        near = points[np.linalg.norm(points - centre, axis=1) <= radius + 0.02]
        return (near, "touching_objects") if len(near) >= 10 else (points, "touching_objects")

    def _capped(self, points: np.ndarray) -> np.ndarray:
        points = voxel_downsample(points, self.config.model_voxel)
        if len(points) > self.config.max_model_points:
            points = points[np.random.default_rng(0).choice(len(points), self.config.max_model_points, replace=False)]
        return points

    def _initialise_known(self, points: np.ndarray, support: np.ndarray | None) -> TrackResult:
        from perception.model_registration import register_model

        found = register_model(self.known_model, points, support)
        if found.fitness < self.config.min_fitness:
            return TrackResult("no_object", None, found.fitness, found.rmse, None,
                               f"the known model explains {found.fitness:.0%} of the view")
        self.pose, self.model = snapped_pose(found.pose), self._capped(self.known_model)
        self._view_centre = points.mean(axis=0)
        return TrackResult("initialised", self.pose.copy(), found.fitness, found.rmse, self.known_model.copy())

    def update(self, points: np.ndarray | None, support: np.ndarray | None = None) -> TrackResult:
        """One frame's segmented object points (base frame), or None when no object was found; `support`: the
        plane the object rests on (a, b, c, d, base frame), which a known model's first registration uses."""
        if points is None or len(points) < 10:
            self.lost = self.model is not None
            return TrackResult("no_object", self.pose, 0.0, float("inf"), None)
        if self.lost and self._lost_frames >= self.config.restart_after:
            self.reset()
        if self.model is None and self.known_model is not None:
            return self._initialise_known(points, support)
        if self.model is None:
            centre = points.mean(axis=0)
            self.pose = np.eye(4)
            self.pose[:3, 3] = centre
            self.model = voxel_downsample(points - centre, self.config.model_voxel)
            self._view_centre = centre
            return TrackResult("initialised", self.pose.copy(), 1.0, 0.0, self.model.copy())
        detail = ""
        if not self.lost:
            points, detail = self._near_prediction(points)
        if self.lost:  # re-detect: the last orientation, moved to the new detection's centroid
            initial = self.pose.copy()
            model_centre = self.model.mean(axis=0) @ initial[:3, :3].T + initial[:3, 3]
            initial[:3, 3] += points.mean(axis=0) - model_centre
        else:
            initial = self._velocity @ self.pose
        weighed = self.config.degenerate_ratio > 0 and not self.lost
        pose, (fitness, rmse) = self._register(points, initial, self._prior(points) if weighed else None)
        jump = np.linalg.inv(self.pose) @ pose
        too_far = np.linalg.norm(jump[:3, 3]) > self.config.max_jump * (4 if self.lost else 1)
        too_turned = _so3_angle_deg(jump[:3, :3]) > self.config.max_jump_deg * (2 if self.lost else 1)
        if fitness < self.config.min_fitness or too_far or too_turned:
            self.lost = True
            self._lost_frames += 1
            self._velocity, self._moving, self._view_centre = np.eye(4), False, None
            return TrackResult("lost", self.pose.copy(), fitness, rmse, None)
        self._lost_frames = 0
        state = "redetected" if self.lost else "tracking"
        # a re-detection's jump is not motion: predict from rest after it
        self._velocity = np.eye(4) if self.lost else pose @ np.linalg.inv(self.pose)
        self._moving = not self.lost
        self.pose, self.lost, self._view_centre = pose, False, points.mean(axis=0)
        if self.known_model is not None:
            return TrackResult(state, pose.copy(), fitness, rmse, self.known_model.copy(), detail)
        object_points = (points - pose[:3, 3]) @ pose[:3, :3]
        if self.config.fuse:
            self.model = self._capped(np.concatenate([self.model, object_points]))
        return TrackResult(state, pose.copy(), fitness, rmse, object_points, detail)
