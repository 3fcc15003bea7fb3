"""Cutting the robot out of the camera's cloud: points inside any of the
robot's collision primitives (at the measured joint state, inflated by a
margin) are not the object. Without it the hand, coming down to grasp, is the
largest cluster in the workspace."""

from __future__ import annotations

import numpy as np

from planner.robots.description import Assembly


class RobotSelfFilter:
    def __init__(self, assembly: Assembly, margin: float = 0.01):
        from planner.motion.whole_body_ik import collision_primitives
        from planner.robots.placo_model import WholeBodyModel

        self.model = WholeBodyModel(assembly)
        self.primitives = collision_primitives(assembly)
        self.margin = margin

    def keep(self, points: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """Boolean mask of the points that are not on the robot at configuration `joints`."""
        self.model.set_joints(joints)
        keep = np.ones(len(points), dtype=bool)
        poses = {}
        for p in self.primitives:
            if p.link not in poses:
                poses[p.link] = self.model.frame_pose(p.link)
            world = poses[p.link] @ p.origin
            local = (points - world[:3, 3]) @ world[:3, :3]  # points in the primitive's frame
            if p.kind == "box":
                inside = np.all(np.abs(local) <= np.asarray(p.size) / 2 + self.margin, axis=1)
            elif p.kind == "sphere":
                inside = np.linalg.norm(local, axis=1) <= p.size[0] + self.margin
            else:
                inside = (np.linalg.norm(local[:, :2], axis=1) <= p.size[0] + self.margin) & (
                    np.abs(local[:, 2]) <= p.size[1] / 2 + self.margin)
            keep &= ~inside
        return keep
