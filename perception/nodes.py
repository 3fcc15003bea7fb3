"""The perception node: depth + camera info + extrinsics (+ joint states, to cut
the robot out) -> segmented object cloud -> tracked pose, every frame.

Nothing here raises into the runner: an empty or corrupt frame, no object, a
lost track or a silent camera each come out as a state on /object/track, and
the node carries on when the input recovers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from core.messages import (
    CameraInfo, ColorImage, DepthImage, JointState, Level, ObjectTrack, PointCloud, Transform, Transforms,
)
from core.node import Node
from core.poses import pose_from_xyz_rpy
from perception.cloud import SegmentationConfig
from perception.tracking import TrackerConfig


@dataclass(frozen=True)
class PerceptionParams:
    robot: str = "xarm7"
    hand: str = "leap"
    segmentation: SegmentationConfig = SegmentationConfig()
    """Depth -> the object's points: workspace box, depth range, table plane, clustering, pixel stride."""
    tracker: TrackerConfig = TrackerConfig()
    """The object's pose from frame to frame: backend (open3d GICP or kiss-icp), thresholds, model fusion."""
    points: int = 512
    """Object points published (farthest-point sampled): the grasp model's input size."""
    camera_timeout_s: float = 1.0
    """No depth frame for this long: the camera is reported silent."""
    object_model: str = ""
    """The object's mesh (a file, a named object or an object-set id: core.objects.named_object), registered
    to the first view and tracked: the track's points are then the whole mesh surface in the tracked pose, not
    the camera's side of it (perception/tracking.py). Empty: the model is built from the views."""
    object_frame: str = "object"


class PerceptionNode(Node):
    Params = PerceptionParams
    inputs = {"depth": DepthImage, "camera_info": CameraInfo, "tf": Transforms, "arm_state": JointState,
              "hand_state": JointState}
    outputs = {"track": ObjectTrack, "object_pose": Transforms, "object_cloud": PointCloud}

    def start(self) -> None:
        from core.robots.description import load_assembly
        from perception.self_filter import RobotSelfFilter
        from perception.tracking import ObjectTracker

        p = self.params
        self.assembly = load_assembly(p.hand, p.robot)
        self.robot_filter = RobotSelfFilter(self.assembly)
        known = None
        if p.object_model:
            from core.object_set import named_object
            from core.objects import surface_points

            known = surface_points(named_object(p.object_model), 3000)[0]
        self.tracker = ObjectTracker(p.tracker, known)
        self.info: CameraInfo | None = None
        self.extrinsics: dict[str, np.ndarray] = {}
        self.joints: dict[str, np.ndarray] = {}
        self.last_frame: float | None = None
        """s on the node's clock (simulated time in a lockstep graph); silence counts from the first tick."""
        self.silent = False
        self.table: np.ndarray | None = None
        """The last table plane seen (base frame): it does not move, and the arm may hide it later."""

    def on_message(self, port: str, message) -> None:
        if port == "camera_info":
            self.info = message
        elif port == "tf":
            for t in message.transforms:
                if t.parent == self.assembly.root_link:
                    self.extrinsics[t.child] = np.asarray(t.matrix)
        elif port in ("arm_state", "hand_state"):
            self.joints[port] = np.asarray(message.position)
        elif port == "depth":
            self.last_frame = self.io.now_ns() / 1e9
            if self.silent:
                self.silent = False
                self.io.report(Level.INFO, "camera_back", "depth frames arrive again")
            self._process(message)

    def _publish(self, track: ObjectTrack) -> None:
        self.io.publish("track", track)
        if track.pose is not None and track.state in ("initialised", "tracking", "redetected"):
            self.io.publish("object_pose", Transforms(track.stamp_ns, (
                Transform(self.assembly.root_link, self.params.object_frame, track.pose),)))
            if track.points is not None:
                cloud = track.points @ track.pose[:3, :3].T + track.pose[:3, 3]
                self.io.publish("object_cloud", PointCloud(track.stamp_ns, self.assembly.root_link, cloud))

    def _status(self, frame: DepthImage, state: str, detail: str) -> ObjectTrack:
        return ObjectTrack(frame.stamp_ns, self.assembly.root_link, state, detail, self.tracker.pose, None,
                           publish_ns=self.io.now_ns(), support_plane=self.table)

    def _process(self, frame: DepthImage) -> None:
        from perception.cloud import farthest_point_sample, segment_object

        if self.info is None or frame.frame_id not in self.extrinsics:
            self._publish(self._status(frame, "no_input", f"waiting for camera info and the base -> {frame.frame_id} transform"))
            return
        try:
            not_robot = None
            if len(self.joints) == 2:
                q = np.concatenate([self.joints["arm_state"], self.joints["hand_state"]])
                not_robot = lambda pts: self.robot_filter.keep(pts, q)  # noqa: E731
            seg = segment_object(frame.depth_mm, self.info.intrinsics, self.extrinsics[frame.frame_id],
                                 self.params.segmentation, not_robot=not_robot)
            self.table = seg.table if seg.table is not None else self.table
            result = self.tracker.update(seg.points, self.table)
        except ValueError as exc:  # a frame that does not fit its intrinsics, a degenerate cloud
            self._publish(self._status(frame, "error", str(exc)))
            return
        detail = result.detail if seg.status == "ok" else seg.status
        points = None
        if result.object_points is not None and len(result.object_points):
            points = farthest_point_sample(result.object_points, self.params.points)
        self._publish(ObjectTrack(frame.stamp_ns, self.assembly.root_link, result.state, detail, result.pose, points,
                                  result.fitness, result.inlier_rmse, self.io.now_ns(), self.table))

    def tick(self, now_ns: int) -> None:
        if self.last_frame is None:
            self.last_frame = now_ns / 1e9
        silence = now_ns / 1e9 - self.last_frame
        if silence > self.params.camera_timeout_s and not self.silent:
            self.silent = True
            self.io.report(Level.ERROR, "camera_silent", f"no depth frame for {silence:.1f} s")
            self.io.publish("track", ObjectTrack(now_ns, self.assembly.root_link, "no_input",
                                                 f"camera silent for {silence:.1f} s", self.tracker.pose, None,
                                                 publish_ns=now_ns, support_plane=self.table))


@dataclass(frozen=True)
class RealSenseParams:
    serial: str = ""
    width: int = 640
    height: int = 480
    fps: int = 30
    """Also the node's rate_hz."""
    base_frame: str = "link_base"
    extrinsic_xyz: tuple[float, float, float] = (0.95, 0.0, 0.65)
    """Camera optical frame in the base frame (m): measure it, or estimate it with a ChArUco board."""
    extrinsic_rpy: tuple[float, float, float] = (-2.27, 0.0, 1.5708)
    reconnect_s: float = 1.0


class RealSenseNode(Node):
    """Publishes what the twin camera publishes (depth, colour, camera info, base -> camera), from a D4xx."""

    Params = RealSenseParams
    outputs = {"depth": DepthImage, "color": ColorImage, "camera_info": CameraInfo, "tf": Transforms}
    rs = None
    """The pyrealsense2 module (tests give a stand-in)."""

    def start(self) -> None:
        from perception.realsense import RealSenseCamera, RealSenseConfig

        p = self.params
        self.camera = RealSenseCamera(RealSenseConfig(p.serial, p.width, p.height, p.fps), rs=self.rs)
        self.camera.connect()
        self.extrinsic = pose_from_xyz_rpy(p.extrinsic_xyz, p.extrinsic_rpy)
        self.lost_since: float | None = None
        self.last_try = 0.0

    def tick(self, now_ns: int) -> None:
        from perception.realsense import CameraError

        if self.lost_since is not None:
            if time.monotonic() - self.last_try < self.params.reconnect_s:
                return
            self.last_try = time.monotonic()
            if not self.camera.reconnect():
                return
            self.io.report(Level.INFO, "camera_back", f"RealSense {self.camera.serial} reconnected")
            self.lost_since = None
        try:
            frame = self.camera.read_frame()
        except CameraError as exc:
            self.lost_since = self.last_try = time.monotonic()
            self.io.report(Level.ERROR, "camera_lost", str(exc))
            return
        stamp = frame.stamp_ns
        self.io.publish("tf", Transforms(stamp, (Transform(self.params.base_frame, frame.frame_id, self.extrinsic),)))
        self.io.publish("camera_info", CameraInfo(stamp, frame.frame_id, frame.intrinsics))
        self.io.publish("depth", DepthImage(stamp, frame.frame_id, frame.depth_mm))
        if frame.color is not None:
            self.io.publish("color", ColorImage(stamp, frame.frame_id, frame.color))

    def close(self) -> None:
        if hasattr(self, "camera"):
            self.camera.close()
