"""How close the open hand passes the object on a plan's way in: the hand's collision primitives
(core.robots.hand_model.HandModel) posed by the whole-body model at configurations along the legs to the
pre-grasp, against points on the object's (completed) surface. The lift prediction simulates the approach on
a solid guessed from one view; a hand that passes that solid by a few millimetres can hit the real object,
whose hidden side the guess gets wrong by about as much (a bottle 2.5 mm wider and 4 mm off), and knock it
over before the close."""

from __future__ import annotations

import numpy as np
import torch

from planner.motion.grasp_execution import GraspPlan

APPROACH_LEGS = ("depart", "via", "pregrasp")
"""GraspPlan.legs() that carry the open hand towards the pre-grasp (the next leg moves in to the grasp, and
is meant to reach the object)."""


class HandObjectClearance:
    def __init__(self, ik, hand_model):
        """`ik`: the whole-body IK (planner.motion.whole_body_ik.WholeBodyIK) whose forward kinematics pose the
        hand links; `hand_model`: the hand's HandModel (its link names are links of the whole body)."""
        self.ik, self.hand = ik, hand_model
        self.links = list(hand_model.link_names)

    def at(self, configurations: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K,) m from the hand to the nearest of `points` (N, 3; base frame) at each whole-body configuration
        (K, n); negative: a point inside the hand."""
        poses = np.stack([np.stack([f[link] for link in self.links])
                          for f in (self.ik.forward(q, self.links) for q in configurations)])
        dtype = self.hand.dtype
        cloud = torch.as_tensor(points, dtype=dtype)[None].expand(len(poses), -1, -1)
        with torch.no_grad():
            return self.hand.signed_distance(cloud, torch.as_tensor(poses, dtype=dtype)).amin(-1).numpy()

    def approach(self, plan: GraspPlan, points: np.ndarray, step: float = 0.05) -> float:
        """m: the closest the hand comes to `points` on the plan's legs to the pre-grasp, sampled at most
        `step` rad apart."""
        samples = []
        for name, a, b in plan.legs():
            if name in APPROACH_LEGS:
                count = max(1, int(np.ceil(np.abs(b - a).max() / step)))
                samples += [a + s * (b - a) for s in np.linspace(0.0, 1.0, count + 1)[1:]]
        return float(self.at(np.asarray(samples), points).min()) if samples else float("inf")
