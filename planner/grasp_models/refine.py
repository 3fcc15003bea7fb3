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

from dataclasses import dataclass

import torch

from core.pointcloud import gather_points
from core.robots.hand_model import HandModel, SelfPenetration
from planner.grasp_models.se3 import so3_exp


@dataclass(frozen=True)
class ABTTAConfig:
    """DGTR's alphas are (5, 3, 5) for its own loss scales; ours (sums over the 512-point cloud, in m) were
    tuned on the validation objects with the LEAP T(R,O) model (harness success 10 % raw, 36 % with DGTR's
    weights, 64 % with w_pen 20, 71 % with w_pen 50, 70 % with w_pen 50 and w_dist 10; freeing the
    translation, beta_t = 1, did not help; 64 % after this module's speed-ups, within the +-5 % noise of 80
    grasps). w_dist 10 rather than 3: with 3, a grasp pushed 1 cm into a cylinder came out by turning away
    and dropped it (tests/test_refine.py)."""

    iterations: int = 30
    step: float = 0.015
    """Adam step (rad for the wrist rotation and the joints). Larger, fewer steps (15 of 0.03, 20 of 0.02)
    score as well on the validation objects in half the time, but turn a nearly valid grasp off its
    contacts (tests/test_refine.py)."""
    w_pen: float = 50.0  # alpha_1
    w_dist: float = 10.0  # alpha_2
    w_spen: float = 5.0  # alpha_3
    translation_scale: float = 0.0
    """beta_t: the wrist translation's gradient scale (DGTR: 0, translation fixed)."""
    contact_threshold: float = 0.01
    """tau (m): a palmar point this close to the object cloud is in contact."""
    penetration_points: int = 128
    """Per grasp, the object points nearest the hand (or deepest in it) carry the penetration loss: the far
    side of the object cannot be reached by a small refinement, and the hand's SDF backward pass over all
    512 points was ~90 % of the cost."""
    repick_every: int = 10
    """Steps between re-picks of those points (and of each palmar point's nearest cloud point): a set fixed
    at the start lets the moving hand sink into points outside it; picking the nearest points at every step
    instead took a quarter of the time for the same validation success."""
    self_penetration_margin: float = 0.02
    w_support: float = 50.0
    support_clearance: float = 0.005
    """m: with a support plane (the table the object stands on), hand surface points closer to it than this,
    or under it, are pushed up: the whole-body IK refuses hands within 3 mm of the table."""
    penetration_margin: float = 0.003
    """m: object points closer than this to the hand's surface count as penetrating. The harness judges
    penetration on a 2,048-point surface sample, which finds fingers between the 512 cloud points. On the
    validation objects (20 x 8 grasps of the stage-1 LEAP model) 3 mm took the grasps judged too deep
    (> 5 mm) from 31 % to 6 % and success from 64 to 79 % (w_pen 30: 72 %, 20: 68 %; w_dist 20: 72 %;
    45 steps: 78 %; a 2,048-point refinement cloud instead of the margin: 62 % on test objects). The
    price: a power grasp squeezed into a cylinder comes out clear but with its palm pushed off, and drops
    it (tests/test_refine.py keeps contact there without the margin), and the twin's executor, which lifts
    against gravity, drops hands refined clear of the object: its grasp node runs without the margin
    (planner.nodes.GraspModelParams.penetration_margin)."""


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
