"""CPU depth camera for the twin: open3d ray casting in the manner of an Intel RealSense D435.

Frames follow REP-103: a pose is "world <- frame" as a 4x4 matrix, and the
camera's optical frame has z forward, x right, y down. Pixel (u, v) has its
centre at integer coordinates (OpenCV), so an image spans [-0.5, w - 0.5] and
a centred principal point is ((w - 1) / 2, (h - 1) / 2).

Depth is the optical z coordinate of the first hit (what a stereo camera
reports), not the length of the ray. Meshes are moved into the optical frame
each frame, so the rays never change and are built once per renderer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import open3d.core as o3c

from core.messages import CameraIntrinsics


# D435 depth module at 640x480: about 87 x 58 degrees.
D435_640x480 = CameraIntrinsics.from_fov(640, 480, 87.0, 58.0)


# eq=False: comparing ndarray fields with == is ambiguous; identity is what a mesh's equality means here.
@dataclass(frozen=True, eq=False)
class TriangleMesh:
    vertices: np.ndarray  # (V, 3) float, metres, in the mesh's own frame
    triangles: np.ndarray  # (F, 3) int, indices into vertices

    def __post_init__(self) -> None:
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3:
            raise ValueError(f"triangles must be (F, 3), got {self.triangles.shape}")
        if not np.issubdtype(self.triangles.dtype, np.integer):
            raise ValueError(f"triangles must be integer indices, got {self.triangles.dtype}")
        if self.triangles.size and (self.triangles.min() < 0 or self.triangles.max() >= len(self.vertices)):
            raise ValueError(f"triangle indices out of range for {len(self.vertices)} vertices")


@dataclass(frozen=True)
class DepthNoise:
    """D435-like noise, all seeded through the rng passed in."""

    enabled: bool = False
    std_at_1m: float = 0.0015  # axial noise std in metres at 1 m; grows with depth squared (stereo)
    dropout: float = 0.01  # probability a valid pixel reads 0 (missing)
    edge_dropout: float = 0.5  # probability a pixel at a depth discontinuity reads 0
    edge_threshold: float = 0.02  # metres of depth jump to a neighbour that counts as a discontinuity

    def __post_init__(self) -> None:
        if self.std_at_1m < 0:
            raise ValueError(f"std_at_1m must be >= 0, got {self.std_at_1m}")
        for name in ("dropout", "edge_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.edge_threshold <= 0:
            raise ValueError(f"edge_threshold must be > 0, got {self.edge_threshold}")


def look_at(eye, target, up=(0, 0, 1)) -> np.ndarray:
    """4x4 pose world <- camera optical frame (REP-103 optical convention: z forward, x right, y down)."""
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    forward = target - eye
    if np.linalg.norm(forward) < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z = forward / np.linalg.norm(forward)
    right = np.cross(z, up)
    if np.linalg.norm(right) < 1e-9 * np.linalg.norm(up):
        raise ValueError("look_at: viewing direction is parallel to up")
    x = right / np.linalg.norm(right)
    y = np.cross(z, x)  # completes a right-handed frame; points away from up
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, y, z])
    pose[:3, 3] = eye
    return pose


def _rigid_inverse(pose: np.ndarray) -> np.ndarray:
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def _check_pose(name: str, pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 matrix, got shape {pose.shape}")
    return pose


def _unit_ray_directions(intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) unit directions through the pixel centres, in the optical frame."""
    u = np.arange(intrinsics.width, dtype=np.float64)
    v = np.arange(intrinsics.height, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    dirs = np.stack([(uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy,
                     np.ones_like(uu)], axis=-1)
    return dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


class RaycastDepthRenderer:
    def __init__(self, intrinsics: CameraIntrinsics, min_depth: float = 0.1, max_depth: float = 3.0):
        if not 0.0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        self.intrinsics = intrinsics
        self.min_depth, self.max_depth = min_depth, max_depth
        dirs = _unit_ray_directions(intrinsics)
        # t_hit is in units of the direction's length, so with unit directions
        # it is the range, and range * cos(angle to the axis) = range * d_z is depth.
        self._dir_z = dirs[..., 2].astype(np.float32)
        rays = np.concatenate([np.zeros_like(dirs), dirs], axis=-1).astype(np.float32)
        self._rays = o3c.Tensor(rays)

    def render(self, meshes: Sequence[TriangleMesh], poses: Sequence[np.ndarray], camera_pose: np.ndarray) -> np.ndarray:
        """Depth in metres, float32 (H, W), along the optical z axis (not ray length!), 0 where nothing is hit
        or outside [min_depth, max_depth]. poses[i] is world <- mesh i (4x4); camera_pose is world <- optical."""
        if len(meshes) != len(poses):
            raise ValueError(f"got {len(meshes)} meshes but {len(poses)} poses")
        vertices, triangles = self._optical_frame_soup(meshes, poses, _check_pose("camera_pose", camera_pose))
        # RaycastingScene cannot move geometry it holds, so each frame builds a fresh one;
        # its (single-threaded) BVH build is most of the frame time.
        scene = o3d.t.geometry.RaycastingScene()
        if len(triangles):
            scene.add_triangles(o3c.Tensor(vertices), o3c.Tensor(triangles))
        t_hit = scene.cast_rays(self._rays)["t_hit"].numpy()  # inf where nothing is hit
        depth = t_hit * self._dir_z  # misses stay inf and are cleared with the out-of-range hits
        depth[~((depth >= self.min_depth) & (depth <= self.max_depth))] = 0.0
        return depth

    @staticmethod
    def _optical_frame_soup(meshes: Sequence[TriangleMesh], poses: Sequence[np.ndarray],
                            camera_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All meshes' vertices in the optical frame (float32) and their triangles re-indexed (uint32)."""
        optical_from_world = _rigid_inverse(camera_pose)
        n_vertices = sum(len(m.vertices) for m in meshes)
        n_triangles = sum(len(m.triangles) for m in meshes)
        vertices = np.empty((n_vertices, 3), dtype=np.float32)
        triangles = np.empty((n_triangles, 3), dtype=np.uint32)
        v0 = f0 = 0
        for i, (mesh, pose) in enumerate(zip(meshes, poses)):
            transform = optical_from_world @ _check_pose(f"poses[{i}]", pose)
            v1, f1 = v0 + len(mesh.vertices), f0 + len(mesh.triangles)
            vertices[v0:v1] = mesh.vertices @ transform[:3, :3].T + transform[:3, 3]
            triangles[f0:f1] = mesh.triangles + v0
            v0, f0 = v1, f1
        return vertices, triangles


def _edge_mask(depth_m: np.ndarray, threshold: float) -> np.ndarray:
    """Valid pixels whose depth jumps by more than threshold to a 4-neighbour.

    An invalid (0) neighbour counts as a jump: a silhouette against no return is
    an edge to the stereo matcher too. Borders replicate, so they are no edge.
    """
    padded = np.pad(depth_m, 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    edge = np.zeros(depth_m.shape, dtype=bool)
    for neighbour in (padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]):
        edge |= np.abs(neighbour - centre) > threshold
    return edge & (depth_m > 0)


def apply_noise(depth_m: np.ndarray, noise: DepthNoise, rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of depth_m (metres, 0 = invalid): axial Gaussian noise with std std_at_1m * z^2,
    and pixels that read 0 with probability edge_dropout at discontinuities, dropout elsewhere."""
    noisy = np.array(depth_m, dtype=np.result_type(depth_m, np.float32), copy=True)
    if not noise.enabled:
        return noisy
    valid = noisy > 0
    # Fixed draws per pixel, whatever the content: same seed and size, same random stream.
    gaussian = rng.standard_normal(noisy.shape)
    uniform = rng.random(noisy.shape)
    drop_probability = np.where(_edge_mask(noisy, noise.edge_threshold), noise.edge_dropout, noise.dropout)
    noisy += (gaussian * noise.std_at_1m * noisy * noisy).astype(noisy.dtype)
    # A reading pushed to or below zero has no meaning; the camera reports it missing.
    noisy[~valid | (uniform < drop_probability) | (noisy <= 0)] = 0.0
    return noisy


def to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """uint16 millimetres, rounded to nearest (ties to even); 0 = invalid, including NaN, inf,
    negative values and anything beyond 65535 mm."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * 1000.0)
    with np.errstate(invalid="ignore"):  # NaN compares False, so it ends up invalid
        representable = (mm > 0) & (mm <= np.iinfo(np.uint16).max)
    return np.where(representable, mm, 0).astype(np.uint16)


def _imwrite(path, image: np.ndarray) -> Path:
    """Write a PNG, creating missing parent directories; OSError if OpenCV cannot write it."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: depth images are written as PNG, expected a .png suffix")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):  # OpenCV reports failure only through this flag
        raise OSError(f"could not write {path} (is it a directory, or not writable?)")
    return path


def _check_depth_mm(depth_mm: np.ndarray) -> None:
    if depth_mm.dtype != np.uint16 or depth_mm.ndim != 2:
        raise ValueError(f"depth_mm must be a 2-D uint16 array, got {depth_mm.dtype} {depth_mm.shape}")


def write_depth_png(path, depth_mm: np.ndarray) -> Path:
    """16-bit single-channel PNG of millimetres (lossless; read back with cv2.IMREAD_UNCHANGED)."""
    _check_depth_mm(depth_mm)
    return _imwrite(path, depth_mm)


def write_depth_preview_png(path, depth_mm: np.ndarray) -> Path:
    """8-bit colour PNG for people: turbo map stretched over this image's valid depths, invalid black."""
    _check_depth_mm(depth_mm)
    valid = depth_mm > 0
    scaled = np.zeros(depth_mm.shape, dtype=np.uint8)
    if valid.any():
        near, far = int(depth_mm[valid].min()), int(depth_mm[valid].max())
        stretch = 255.0 / max(far - near, 1)
        scaled[valid] = np.round((depth_mm[valid].astype(np.float64) - near) * stretch).astype(np.uint8)
    colour = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    colour[~valid] = 0
    return _imwrite(path, colour)
