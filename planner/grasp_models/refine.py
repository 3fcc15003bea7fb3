"""AB-TTA, DGTR's adversarial-balanced test-time adaptation (Sec. 3.4): predicted
grasps refined in the hand's parameter space by a pair of opposed losses - object
points inside the hand push it out, palmar points that touched the object (in
the prediction or now) pull it back - plus self-penetration. The wrist
translation's gradient is scaled by beta_t (0 in DGTR: only the wrist rotation
and the joints move), so the penetration loss cannot be "solved" by backing
the hand away. It uses only the object's point cloud, no mesh, and, where the
object stands on a table, the table's plane, which the hand must stay above.

The loss's gradient runs through a graph recorded per input shape
(planner.grasp_models.recording: the same gradient in half the time at one
grasp), recorded on a shape's second use, so that a one-off refinement
(`deploy grasp`) does not pay the second it takes. Adam's update is written
out on the one parameter vector in torch.optim.Adam's order of operations (the
refined grasps are the same to the bit as with it).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from core.pointcloud import gather_points
from core.robots.hand_model import HandModel, SelfPenetration
from planner.grasp_models.config import ABTTAConfig
from planner.grasp_models.recording import record, shape_key
from planner.grasp_models.se3 import so3_exp

ADAM_BETAS, ADAM_EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam's defaults


class ABTTA:
    def __init__(self, hand: HandModel, config: ABTTAConfig = ABTTAConfig()):
        self.hand, self.config = hand, config
        self.self_penetration = SelfPenetration(hand, config.self_penetration_margin)
        self.lower, self.upper = hand.kinematics.lower, hand.kinematics.upper
        self._traced: dict[tuple, torch.jit.ScriptModule | None] = {}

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

    @staticmethod
    def posed(x: torch.Tensor, wrist: torch.Tensor) -> torch.Tensor:
        """The wrist (B, 4, 4) turned by x[:, :3] (axis-angle, about its own origin) and shifted by x[:, 3:6]."""
        rotation = so3_exp(x[:, :3]) @ wrist[:, :3, :3]
        translation = wrist[:, :3, 3:] + x[:, 3:6, None]
        return torch.cat([torch.cat([rotation, translation], 2), wrist[:, 3:]], 1)

    def gradient(self, x: torch.Tensor, wrist: torch.Tensor, touched: torch.Tensor, near_hand: torch.Tensor,
                 targets: torch.Tensor, *support: torch.Tensor) -> torch.Tensor:
        """d(summed loss)/dx for parameters x (B, 6 + n) = [turn, shift, joints] of `wrist`, autograd's (eager);
        the shift's gradient scaled by beta_t. `support`: the plane, or nothing."""
        with torch.enable_grad():
            x = x.detach().requires_grad_(True)
            loss = self._loss(self.posed(x, wrist), x[:, 6:], touched, near_hand, targets,
                              support[0] if support else None)
            (grad,) = torch.autograd.grad(loss.sum(), x)
        scale = torch.ones(x.shape[1], dtype=x.dtype)
        scale[3:6] = self.config.translation_scale
        return grad * scale

    def _gradient_for(self, inputs: tuple[torch.Tensor, ...]) -> Callable[..., torch.Tensor]:
        """`gradient` for inputs of these shapes: eager in the first refinement that meets them, through a
        graph recorded in the second and after."""
        key = shape_key(inputs)
        if key not in self._traced:
            self._traced[key] = None
            return self.gradient
        if self._traced[key] is None:
            self._traced[key] = record(self.gradient, inputs)
        return self._traced[key]

    def _pick(self, poses: torch.Tensor, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cloud points the losses look at until the next re-pick: those nearest the hand (or deepest in
        it) and each palmar point's nearest one (cdist's own gradient is slow, and the hand moves little
        between re-picks)."""
        sdf = self.hand.signed_distance(cloud, poses)
        near_hand = gather_points(cloud, sdf.topk(min(self.config.penetration_points, cloud.shape[1]), dim=-1,
                                                  largest=False).indices)
        targets = gather_points(cloud, torch.cdist(self.hand.contact_candidates(poses), cloud).argmin(-1))
        return near_hand, targets

    @torch.no_grad()
    def refine(self, wrist: torch.Tensor, joints: torch.Tensor, cloud: torch.Tensor,
               support: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """wrist (B, 4, 4), joints (B, n), cloud (N, 3) or (B, N, 3) in the object frame -> refined wrist, joints.
        `support`: (4,) plane a x + b y + c z + d = 0 (tensor or array) in the object frame, unit normal up, that the hand must
        stay above (the table), or None."""
        cfg, dtype = self.config, self.hand.dtype
        plane = () if support is None else (torch.as_tensor(support, dtype=dtype),)
        wrist, joints = wrist.to(dtype), joints.to(dtype)
        cloud = cloud.to(dtype)
        cloud = cloud.expand(len(wrist), -1, -1) if cloud.ndim == 2 else cloud
        coarse = self.hand.contact_candidates(self.hand.link_poses(joints, wrist))
        touched = torch.cdist(coarse, cloud).amin(-1) < cfg.contact_threshold
        x = torch.cat([torch.zeros(len(wrist), 6, dtype=dtype), joints], 1)
        mean, square = torch.zeros_like(x), torch.zeros_like(x)
        (beta1, beta2), lower, upper = ADAM_BETAS, self.lower, self.upper
        for step in range(cfg.iterations):
            if step % cfg.repick_every == 0:
                near_hand, targets = self._pick(self.hand.link_poses(x[:, 6:], self.posed(x, wrist)), cloud)
            inputs = (x, wrist, touched, near_hand, targets, *plane)
            if step == 0:
                gradient = self._gradient_for(inputs)
            grad = gradient(*inputs)
            mean.lerp_(grad, 1 - beta1)
            square.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            denominator = (square.sqrt() / (1 - beta2 ** (step + 1)) ** 0.5).add_(ADAM_EPS)
            x = x.addcdiv(mean, denominator, value=-cfg.step / (1 - beta1 ** (step + 1)))
            x[:, 6:] = torch.minimum(torch.maximum(x[:, 6:], lower), upper)
        return self.posed(x, wrist), x[:, 6:].clone()
