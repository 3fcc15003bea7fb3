"""Cutting the robot out of the camera's cloud: points inside any of the
robot's collision primitives (meshes as their bounding boxes, the geometry
PlaCo plans with), posed by FK at the measured joint state and inflated by a
margin, are not the object. Without it the hand, coming down to grasp, is the
largest cluster in the workspace."""

from __future__ import annotations

import numpy as np

from planner.robots.description import Assembly
from planner.robots.geometry import Primitive, bounding_box, collision_primitives


class RobotSelfFilter:
    def __init__(self, assembly: Assembly, margin: float = 0.01):
        from planner.robots.placo_model import WholeBodyModel

        self.model = WholeBodyModel(assembly)
        self.primitives = {link: [bounding_box(p) for p in prims] for link, prims in collision_primitives(assembly).items()}
        self.margin = margin

    def keep(self, points: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """Boolean mask of the points that are not on the robot at configuration `joints`."""
        self.model.set_joints(joints)
        keep = np.ones(len(points), dtype=bool)
        for link, prims in self.primitives.items():
            pose = self.model.frame_pose(link)
            for prim in prims:
                keep &= ~self._inside(points, pose @ prim.origin, prim)
        return keep

    def _inside(self, points: np.ndarray, world_from_prim: np.ndarray, prim: Primitive) -> np.ndarray:
        """Points within `margin` of the primitive, by axis-aligned inflation in its frame (numpy: this runs on
        every camera frame; the torch SDFs of planner.robots.geometry cost ~70x more here)."""
        local = (points - world_from_prim[:3, 3]) @ world_from_prim[:3, :3]
        if prim.kind == "box":
            return np.all(np.abs(local) <= np.asarray(prim.size) / 2 + self.margin, axis=1)
        if prim.kind == "sphere":
            return np.linalg.norm(local, axis=1) <= prim.size[0] + self.margin
        radius, length = prim.size
        return (np.linalg.norm(local[:, :2], axis=1) <= radius + self.margin) & (
            np.abs(local[:, 2]) <= length / 2 + self.margin)
