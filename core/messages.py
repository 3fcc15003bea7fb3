"""Typed messages exchanged between nodes. Every message carries a timestamp
(Unix nanoseconds) and a frame id (REP-103 frames: metres, radians)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class JointState:
    """Measured state of named joints (radians, rad/s, N m for revolute joints)."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    faults: tuple[str, ...] = field(default_factory=tuple)
    """Active device faults by name; empty when healthy."""


@dataclass(frozen=True)
class JointTargets:
    """Position targets for named joints (radians)."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float  # pixels
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, vfov_deg: float) -> CameraIntrinsics:
        """Pinhole whose field of view spans the whole image, principal point at the image centre."""
        for name, fov in (("hfov_deg", hfov_deg), ("vfov_deg", vfov_deg)):
            if not 0.0 < fov < 180.0:
                raise ValueError(f"{name} must be in (0, 180), got {fov}")
        return cls(
            width=width, height=height,
            fx=0.5 * width / math.tan(math.radians(hfov_deg) / 2.0),
            fy=0.5 * height / math.tan(math.radians(vfov_deg) / 2.0),
            cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
        )

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """The same field of view at another resolution (the image edges, at -0.5 and w - 0.5, stay put)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
        )


@dataclass(frozen=True)
class RGBDFrame:
    """One camera frame in the camera's optical frame (z forward, x right, y down)."""

    stamp_ns: int
    frame_id: str
    depth_mm: np.ndarray
    """(H, W) uint16 millimetres, 0 = no reading."""
    intrinsics: CameraIntrinsics
    color: np.ndarray | None = None
    """(H, W, 3) uint8 RGB, where the source has colour."""


@dataclass(frozen=True)
class DepthImage:
    """A depth image in the camera's optical frame."""

    stamp_ns: int
    frame_id: str
    depth_mm: np.ndarray
    """(H, W) uint16 millimetres, 0 = no reading."""


@dataclass(frozen=True)
class ColorImage:
    stamp_ns: int
    frame_id: str
    rgb: np.ndarray
    """(H, W, 3) uint8."""


@dataclass(frozen=True)
class CameraInfo:
    """Intrinsics of the camera that took the image of the same stamp (an undistorted pinhole)."""

    stamp_ns: int
    frame_id: str
    intrinsics: CameraIntrinsics


@dataclass(frozen=True)
class PointCloud:
    stamp_ns: int
    frame_id: str
    points: np.ndarray
    """(N, 3) float32 metres."""


@dataclass(frozen=True)
class Transform:
    """Pose of `child` in `parent` (a 4x4 homogeneous matrix, metres)."""

    parent: str
    child: str
    matrix: np.ndarray


@dataclass(frozen=True)
class Transforms:
    stamp_ns: int
    transforms: tuple[Transform, ...]


@dataclass(frozen=True)
class GraspCandidates:
    """K grasps for one hand, ranked best first, in the object frame `frame_id`."""

    stamp_ns: int
    frame_id: str
    hand: str
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    joints: np.ndarray
    """(K, n) radians."""
    wrist_poses: np.ndarray
    """(K, 4, 4) hand root in the object frame."""
    link_poses: np.ndarray
    """(K, L, 4, 4) every hand link in the object frame."""
    scores: np.ndarray
    """(K,) larger is better (e.g. minus the IK residual)."""


class Level:
    """Severity of a status event (values of foxglove.Log.Level)."""

    DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5


@dataclass(frozen=True)
class Status:
    """An event worth a human's attention: a node lost, a fault, a safe stop."""

    stamp_ns: int
    node: str
    level: int
    event: str
    """Machine-readable kind, e.g. "node_died", "heartbeat_lost", "safe_stop", "fault"."""
    message: str


@dataclass(frozen=True)
class Heartbeat:
    """A node's sign of life, with its subscription drop counters."""

    stamp_ns: int
    node: str
    pid: int
    sequence: int
    drops: dict[str, int] = field(default_factory=dict)
    """Messages dropped per input port since start (latest-only overwrites, full FIFOs)."""


@dataclass(frozen=True)
class ClockTick:
    """One step of a lockstep graph's simulated time (deploy/lockstep.py), from the supervisor."""

    stamp_ns: int
    """Simulated time of the step (ns since the run's start)."""
    step: int
    acting: tuple[str, ...]
    """The nodes that act in this step: new inputs, a tick due, or the first step."""
    ticking: tuple[str, ...]
    """The nodes whose tick() is due."""
    expected: dict[str, int]
    """"node:port" -> messages that port must have received in all, for each acting node's gated ports."""


@dataclass(frozen=True)
class StepDone:
    """A node's answer to a ClockTick: it has dispatched the step's inputs and ticked."""

    stamp_ns: int
    node: str
    step: int
    published: dict[str, int]
    """topic -> messages this node has published on it in all."""


@dataclass(frozen=True)
class SafeStop:
    """Every driver holds, then disables."""

    stamp_ns: int
    reason: str


@dataclass(frozen=True)
class ObjectTrack:
    """The tracked object in one camera frame."""

    stamp_ns: int
    """Capture time of the depth frame."""
    frame_id: str
    """The pose's parent frame (`base`)."""
    state: str
    """initialised | tracking | redetected | lost | no_object | no_input | error"""
    detail: str
    """Why, when there is no good pose (e.g. "empty_depth", "camera silent for 1.2 s")."""
    pose: np.ndarray | None
    """(4, 4) base <- object, None before the first detection."""
    points: np.ndarray | None
    """(N, 3) the object's points in the object frame (what the grasp model takes), None without a fit."""
    fitness: float = 0.0
    inlier_rmse: float = float("inf")
    publish_ns: int = 0
    support_plane: np.ndarray | None = None
    """(4,) the surface the object rests on, a x + b y + c z + d = 0 in `frame_id` with (a, b, c) the unit
    normal pointing up (positive above); None until the table has been seen."""
