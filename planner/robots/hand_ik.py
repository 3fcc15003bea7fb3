"""Batched hand IK: link poses (what T(R,O) predicts) -> wrist pose + joints.

The palm is rigid with the hand root, so the wrist follows in closed form from
the palm's target; the joints then minimise the link-origin position error
plus a small rotation term (Frobenius, smooth everywhere, unlike angle errors
that wrap at pi), by Adam on the batched torch FK, projected onto the limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from planner.robots.hand_model import HandModel


@dataclass(frozen=True)
class HandIKConfig:
    iterations: int = 300
    learning_rate: float = 0.05
    rotation_weight: float = 0.01  # m^2 per unit squared Frobenius error: positions dominate


@dataclass(frozen=True)
class HandIKResult:
    wrist: torch.Tensor  # (B, 4, 4) hand root pose
    joints: torch.Tensor  # (B, n) config order
    position_error: torch.Tensor  # (B,) worst link-origin error, m


def solve_hand_ik(model: HandModel, targets: torch.Tensor, config: HandIKConfig = HandIKConfig()) -> HandIKResult:
    """targets: (B, L, 4, 4) poses of `model.link_names`."""
    if targets.ndim != 4 or targets.shape[1:] != (len(model.link_names), 4, 4):
        raise ValueError(f"expected link poses (B, {len(model.link_names)}, 4, 4) for {model.link_names}")
    if not torch.isfinite(targets).all():
        raise ValueError("link poses contain NaN or inf")
    kin = model.kinematics
    palm = model.link_names.index(kin.assembly.palm_link)
    batch = targets.shape[0]
    zero = torch.zeros(1, kin.dof, dtype=targets.dtype, device=targets.device)
    root_to_palm = model.link_poses(zero, torch.eye(4, dtype=targets.dtype, device=targets.device)[None])[0, palm]
    wrist = targets[:, palm] @ torch.linalg.inv(root_to_palm)

    q = ((kin.lower + kin.upper) / 2).to(targets).expand(batch, -1).clone().requires_grad_()
    optimiser = torch.optim.Adam([q], lr=config.learning_rate)
    for _ in range(config.iterations):
        poses = model.link_poses(q, wrist)
        pos = (poses[..., :3, 3] - targets[..., :3, 3]).square().sum(-1)
        rot = (poses[..., :3, :3] - targets[..., :3, :3]).square().sum((-1, -2))
        loss = (pos + config.rotation_weight * rot).sum()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        with torch.no_grad():
            q.copy_(kin.clamp(q))
    with torch.no_grad():
        poses = model.link_poses(q, wrist)
        error = (poses[..., :3, 3] - targets[..., :3, 3]).norm(dim=-1).amax(-1)
    return HandIKResult(wrist=wrist.detach(), joints=q.detach(), position_error=error)
