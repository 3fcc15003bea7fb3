"""Cutting the robot out of the camera's cloud: points inside any of the
robot's collision primitives (meshes as their bounding boxes, the geometry
PlaCo plans with), posed by FK at the measured joint state and inflated by a
margin, are not the object. Without it the hand, coming down to grasp, is the
largest cluster in the workspace."""

from __future__ import annotations

import numpy as np

from core.robots.description import Assembly
from core.robots.geometry import Primitive, bounding_box, collision_primitives


class RobotSelfFilter:
    def __init__(self, assembly: Assembly, margin: float = 0.01):
        from core.robots.placo_model import WholeBodyModel

        self.model = WholeBodyModel(assembly)
        self.margin = margin
        # one array per primitive kind, so a frame is a few broadcast tests instead of one per primitive
        self.kinds: dict[str, tuple[list[str], np.ndarray, np.ndarray]] = {}
        grouped: dict[str, list[Primitive]] = {}
        for prims in collision_primitives(assembly).values():
            for prim in (bounding_box(p) for p in prims):
                grouped.setdefault(prim.kind, []).append(prim)
        for kind, prims in grouped.items():
            self.kinds[kind] = ([p.link for p in prims], np.stack([p.origin for p in prims]),
                                np.array([self._bounds(p) for p in prims]))

    def _bounds(self, prim: Primitive) -> np.ndarray:
        """Inflated half-extents along the primitive's axes (box), or (radius, half length) (sphere, cylinder)."""
        if prim.kind == "box":
            return np.asarray(prim.size) / 2 + self.margin
        if prim.kind == "sphere":
            return np.array([prim.size[0] + self.margin, 0.0])
        return np.array([prim.size[0] + self.margin, prim.size[1] / 2 + self.margin])

    def keep(self, points: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """Boolean mask of the points that are not on the robot at configuration `joints`."""
        self.model.set_joints(joints)
        poses = {}
        inside = np.zeros(len(points), dtype=bool)
        for kind, (links, origins, bounds) in self.kinds.items():
            world = np.stack([poses.setdefault(link, self.model.frame_pose(link)) for link in links]) @ origins
            rotations, origins_in_world = world[:, :3, :3], world[:, :3, 3]
            # (N, K, 3): every point in every primitive's frame, as one (N, 3) x (3, 3K) product
            local = (points @ rotations.transpose(1, 0, 2).reshape(3, -1)).reshape(len(points), len(links), 3)
            local -= np.einsum("ki,kij->kj", origins_in_world, rotations)
            x, y, z = local[..., 0], local[..., 1], local[..., 2]  # per axis: numpy reduces over a 3-axis slowly
            if kind == "box":
                hit = (np.abs(x) <= bounds[:, 0]) & (np.abs(y) <= bounds[:, 1]) & (np.abs(z) <= bounds[:, 2])
            elif kind == "sphere":
                hit = x * x + y * y + z * z <= bounds[:, 0] ** 2
            else:
                hit = (x * x + y * y <= bounds[:, 0] ** 2) & (np.abs(z) <= bounds[:, 1])
            inside |= hit.any(axis=1)
        return ~inside
