"""Cutting the robot out of the camera's cloud: points inside any of the
robot's collision primitives (meshes as their bounding boxes, the geometry
PlaCo plans with), posed by FK at the measured joint state and inflated by a
margin, are not the object. Without it the hand, coming down to grasp, is the
largest cluster in the workspace."""

from __future__ import annotations

import numpy as np
import torch

from planner.robots.description import Assembly
from planner.robots.geometry import bounding_box, collision_primitives, primitive_sdf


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
            local = torch.as_tensor((points - pose[:3, 3]) @ pose[:3, :3])  # the points in the link frame
            for prim in prims:
                keep &= ~(primitive_sdf(local, prim) <= self.margin).numpy()
        return keep
