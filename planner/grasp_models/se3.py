"""Pose vectors for diffusion: psi = [translation (3), axis-angle (3)] in the
object frame, and their maps to and from 4x4 transforms (batched, torch).

The "log" of a relative transform used for graph edges is this same product
parameterisation (R^3 x so(3)), cheap and smooth away from rotations of pi.
"""

from __future__ import annotations

import torch

EPS = 1e-8


def so3_exp(omega: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle -> (..., 3, 3) rotation (Rodrigues, stable near zero)."""
    theta2 = omega.square().sum(-1, keepdim=True)[..., None]
    theta = theta2.clamp(min=EPS).sqrt()
    small = theta2 < 1e-6
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=EPS))
    k = _hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def so3_log(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation -> (..., 3) axis-angle, valid up to (not at) pi."""
    cos = ((rot.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1 + 1e-7, 1 - 1e-7)
    theta = torch.acos(cos)[..., None]
    vee = torch.stack([rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0],
                       rot[..., 1, 0] - rot[..., 0, 1]], dim=-1)
    scale = torch.where(theta < 1e-4, 0.5 + theta.square() / 12, theta / (2 * torch.sin(theta)))
    return scale * vee


def _hat(v: torch.Tensor) -> torch.Tensor:
    zero = torch.zeros_like(v[..., 0])
    return torch.stack([torch.stack([zero, -v[..., 2], v[..., 1]], -1),
                        torch.stack([v[..., 2], zero, -v[..., 0]], -1),
                        torch.stack([-v[..., 1], v[..., 0], zero], -1)], dim=-2)


def pose_to_vector(pose: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) -> (..., 6) [translation, axis-angle]."""
    return torch.cat([pose[..., :3, 3], so3_log(pose[..., :3, :3])], dim=-1)


def vector_to_pose(psi: torch.Tensor) -> torch.Tensor:
    """(..., 6) [translation, axis-angle] -> (..., 4, 4)."""
    out = torch.zeros(*psi.shape[:-1], 4, 4, dtype=psi.dtype, device=psi.device)
    out[..., :3, :3] = so3_exp(psi[..., 3:])
    out[..., :3, 3] = psi[..., :3]
    out[..., 3, 3] = 1
    return out

