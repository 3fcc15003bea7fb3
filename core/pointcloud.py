"""Point-set utilities shared by the robot model, grasp models and perception:
farthest-point sampling, gathering points by index and basis point set
(BPS) encoding.
"""

from __future__ import annotations

import numpy as np
import torch


def farthest_points(points: torch.Tensor, k: int) -> torch.Tensor:
    """Greedy farthest-point sampling, batched: points (B, N, 3) -> k well-spread indices (B, k), each
    batch starting from its point 0."""
    batch, n = points.shape[:2]
    if k > n:
        raise ValueError(f"cannot pick {k} of {n} points")
    chosen = torch.zeros(batch, k, dtype=torch.long, device=points.device)
    rows = torch.arange(batch, device=points.device)
    dist = (points - points[:, :1]).norm(dim=-1)
    for i in range(1, k):
        chosen[:, i] = dist.argmax(-1)
        dist = torch.minimum(dist, (points - points[rows, chosen[:, i]][:, None]).norm(dim=-1))
    return chosen


def farthest_point_indices(points: np.ndarray, k: int) -> np.ndarray:
    """`farthest_points` of one cloud (N, 3) in numpy."""
    return farthest_points(torch.as_tensor(points)[None], k)[0].numpy()


def gather_points(points: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """points (B, N, 3), indices (B, K) -> the indexed points (B, K, 3)."""
    return torch.gather(points, 1, indices[..., None].expand(-1, -1, points.shape[-1]))


def basis_points(count: int, seed: int) -> np.ndarray:
    """`count` points uniformly inside the unit ball (seeded): the BPS basis."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = rng.uniform(size=(count, 1)) ** (1.0 / 3.0)  # uniform in volume
    return direction * radius


def normalize_to_unit_ball(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(..., N, 3) -> points centred on their centroid and scaled into the unit ball, centroid, scale."""
    centre = points.mean(-2, keepdim=True)
    scale = (points - centre).norm(dim=-1).amax(-1, keepdim=True).clamp(min=1e-9)
    return (points - centre) / scale[..., None], centre.squeeze(-2), scale.squeeze(-1)


def bps_encode(points: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
    """BPS feature: for each basis point, the distance to the nearest point of the cloud.

    points (..., N, 3) already normalised into the unit ball; basis (K, 3) -> (..., K).
    """
    return torch.cdist(basis.expand(*points.shape[:-2], *basis.shape), points).amin(-1)


def sample_mesh_surface(
    vertices: np.ndarray, triangles: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """`count` points uniformly (by area) on a triangle mesh and their face normals."""
    tri = vertices[triangles]  # (F, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    idx = rng.choice(len(tri), size=count, p=area / area.sum())
    u, v = rng.uniform(size=(2, count))
    flip = u + v > 1  # fold the unit square onto the triangle
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    t = tri[idx]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[idx] / np.linalg.norm(cross[idx], axis=1, keepdims=True).clip(min=1e-12)
    return points, normals


class CloudFileError(ValueError):
    """A point-cloud file that is missing, unreadable, empty, not finite or not in metres."""


def load_cloud(path, max_extent: float = 0.5) -> np.ndarray:
    """(N, 3) float64 points (m) from a PLY / PCD / XYZ file (Open3D) or an NPY array of shape (N, 3)."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise CloudFileError(f"point cloud file not found: {path}")
    if path.suffix.lower() == ".npy":
        try:
            points = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise CloudFileError(f"{path}: not a plain NPY array ({exc})") from None
    elif path.suffix.lower() in (".ply", ".pcd", ".xyz", ".pts"):
        import open3d as o3d

        points = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    else:
        raise CloudFileError(f"{path}: unknown point cloud format (PLY, PCD, XYZ, PTS or NPY)")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise CloudFileError(f"{path}: expected (N, 3) points, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise CloudFileError(f"{path}: {int((~np.isfinite(points)).any(1).sum())} points are NaN or inf")
    extent = float(np.ptp(points, axis=0).max())
    if not 0 < extent <= max_extent:
        raise CloudFileError(f"{path}: largest extent {extent:.3g} m; clouds must be of one object, in metres")
    return points
