"""Differentiable signed distance to an object (torch): analytic for primitives,
a precomputed grid (trilinear) for meshes. Normals by central differences,
which are well defined on box faces (autograd of a box SDF is zero exactly on
the surface and silently collapses contact normals)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from core.objects import ObjectSDF, ObjectShape, triangle_mesh
from core.robots.geometry import box_sdf, cylinder_sdf, sphere_sdf


class ObjectField:
    def __init__(self, shape: ObjectShape, grid_resolution: int = 64, margin: float = 0.03,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"):
        self.shape, self.dtype, self.device = shape, dtype, torch.device(device)
        self._size = torch.as_tensor(shape.size, dtype=dtype, device=device) if shape.kind != "mesh" else None
        if shape.kind == "mesh":
            vertices, _ = triangle_mesh(shape)
            self._lo = torch.as_tensor(vertices.min(0) - margin, dtype=dtype, device=device)
            self._hi = torch.as_tensor(vertices.max(0) + margin, dtype=dtype, device=device)
            axes = [np.linspace(a, b, grid_resolution) for a, b in zip(self._lo.tolist(), self._hi.tolist())]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            values = ObjectSDF(shape)(grid).reshape((grid_resolution,) * 3)
            # grid_sample wants (N, C, D, H, W) with x indexing W: store as [z, y, x]
            self._grid = torch.as_tensor(values.transpose(2, 1, 0).copy(), dtype=dtype, device=device)[None, None]

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """(..., 3) object-frame points -> (...) signed distance, negative inside."""
        kind = self.shape.kind
        if kind == "box":
            return box_sdf(points, self._size / 2)
        if kind == "sphere":
            return sphere_sdf(points, self._size[0])
        if kind == "cylinder":
            return cylinder_sdf(points, self._size[0], self._size[1] / 2)
        if kind == "capsule":
            half = self._size[1] / 2
            axis_point = torch.stack([torch.zeros_like(points[..., 0]), torch.zeros_like(points[..., 0]),
                                      points[..., 2].clamp(-half, half)], dim=-1)
            return (points - axis_point).square().sum(-1).clamp(min=1e-24).sqrt() - self._size[0]
        return self._grid_sdf(points)

    def _grid_sdf(self, points: torch.Tensor) -> torch.Tensor:
        inside = torch.maximum(torch.minimum(points, self._hi), self._lo)
        outside = (points - inside).norm(dim=-1)  # beyond the grid: distance to it, plus the border value
        unit = 2 * (inside - self._lo) / (self._hi - self._lo) - 1
        flat = unit.reshape(1, -1, 1, 1, 3)
        value = F.grid_sample(self._grid, flat, mode="bilinear", align_corners=True).reshape(points.shape[:-1])
        return value + outside

    def normals(self, points: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
        """Outward unit normals at (near-surface) points, by central differences."""
        offsets = torch.eye(3, dtype=points.dtype, device=points.device) * eps
        grads = torch.stack([self.sdf(points + o) - self.sdf(points - o) for o in offsets], dim=-1)
        return grads / grads.norm(dim=-1, keepdim=True).clamp(min=1e-12)
