"""AB-TTA, DGTR's adversarial-balanced test-time adaptation (Sec. 3.4): predicted
grasps refined in the hand's parameter space by a pair of opposed losses - object
points inside the hand push it out, palmar points that touched the object (in
the prediction or now) pull it back - plus self-penetration. The wrist
translation's gradient is scaled by beta_t (0 in DGTR: only the wrist rotation
and the joints move), so the penetration loss cannot be "solved" by backing
the hand away. It uses only the object's point cloud, no mesh, and, where the
object stands on a table, the table's plane, which the hand must stay above.
"""

from __future__ import annotations

import torch

from core.pointcloud import gather_points
from core.robots.hand_model import HandModel, SelfPenetration
from planner.grasp_models.config import ABTTAConfig
from planner.grasp_models.se3 import so3_exp


class ABTTA:
    def __init__(self, hand: HandModel, config: ABTTAConfig = ABTTAConfig()):
        self.hand, self.config = hand, config
        self.self_penetration = SelfPenetration(hand, config.self_penetration_margin)
        self.lower, self.upper = hand.kinematics.lower, hand.kinematics.upper

    def _loss(self, wrist: torch.Tensor, joints: torch.Tensor, touched: torch.Tensor, near_hand: torch.Tensor,
              targets: torch.Tensor, support: torch.Tensor | None) -> torch.Tensor:
        """Per-grasp loss; `touched` (B, C): palmar points in contact in the coarse grasp; `near_hand` (B, M, 3):
        the cloud points the penetration term looks at; `targets` (B, C, 3): each palmar point's nearest cloud
        point, whose distance carries the gradient; `support` (4,): a plane the hand must stay above, or None."""
        cfg = self.config
        poses = self.hand.link_poses(joints, wrist)
        pen = (cfg.penetration_margin - self.hand.signed_distance(near_hand, poses)).clamp(min=0).sum(-1)
        distance = (self.hand.contact_candidates(poses) - targets).norm(dim=-1)  # (B, C)
        dist = (distance * ((distance < cfg.contact_threshold) | touched)).sum(-1)
        loss = cfg.w_pen * pen + cfg.w_dist * dist + cfg.w_spen * self.self_penetration(poses)
        if support is not None:
            height = self.hand.surface_points(poses) @ support[:3] + support[3]
            loss = loss + cfg.w_support * (cfg.support_clearance - height).clamp(min=0).sum(-1)
        return loss

    def _pick(self, poses: torch.Tensor, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cloud points the losses look at until the next re-pick: those nearest the hand (or deepest in
        it) and each palmar point's nearest one (cdist's own gradient is slow, and the hand moves little
        between re-picks)."""
        sdf = self.hand.signed_distance(cloud, poses)
        near_hand = gather_points(cloud, sdf.topk(min(self.config.penetration_points, cloud.shape[1]), dim=-1,
                                                  largest=False).indices)
        targets = gather_points(cloud, torch.cdist(self.hand.contact_candidates(poses), cloud).argmin(-1))
        return near_hand, targets

    def refine(self, wrist: torch.Tensor, joints: torch.Tensor, cloud: torch.Tensor,
               support: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """wrist (B, 4, 4), joints (B, n), cloud (N, 3) or (B, N, 3) in the object frame -> refined wrist, joints.
        `support`: (4,) plane a x + b y + c z + d = 0 (tensor or array) in the object frame, unit normal up, that the hand must
        stay above (the table), or None."""
        cfg, dtype = self.config, self.hand.dtype
        support = None if support is None else torch.as_tensor(support, dtype=dtype)
        wrist, joints = wrist.to(dtype), joints.to(dtype)
        cloud = cloud.to(dtype)
        cloud = cloud.expand(len(wrist), -1, -1) if cloud.ndim == 2 else cloud
        with torch.no_grad():
            coarse = self.hand.contact_candidates(self.hand.link_poses(joints, wrist))
            touched = torch.cdist(coarse, cloud).amin(-1) < cfg.contact_threshold
        turn = torch.zeros(len(wrist), 3, dtype=dtype, requires_grad=True)
        shift = torch.zeros(len(wrist), 3, dtype=dtype, requires_grad=True)
        q = joints.clone().requires_grad_(True)
        optimiser = torch.optim.Adam([turn, shift, q], lr=cfg.step)

        def posed() -> torch.Tensor:
            out = wrist.clone()
            out[:, :3, :3] = so3_exp(turn) @ wrist[:, :3, :3]
            out[:, :3, 3] = wrist[:, :3, 3] + shift
            return out

        for step in range(cfg.iterations):
            if step % cfg.repick_every == 0:
                with torch.no_grad():
                    near_hand, targets = self._pick(self.hand.link_poses(q, posed()), cloud)
            optimiser.zero_grad()
            self._loss(posed(), q, touched, near_hand, targets, support).sum().backward()
            shift.grad *= cfg.translation_scale
            optimiser.step()
            with torch.no_grad():
                q.copy_(torch.minimum(torch.maximum(q, self.lower), self.upper))
        with torch.no_grad():
            return posed(), q.detach().clone()
