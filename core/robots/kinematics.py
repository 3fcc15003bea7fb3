"""Batched forward kinematics in torch (pytorch-kinematics) for an assembly:
arm + hand in the base frame, or a hand alone with a floating wrist.

Joints are given in the assembly's config order; pytorch-kinematics orders
them its own way, so the mapping is by name, done once here.
"""

from __future__ import annotations

from collections.abc import Sequence

import pytorch_kinematics as pk
import torch
from pytorch_kinematics.transforms import axis_angle_to_quaternion, quaternion_to_matrix

from core.robots.description import Assembly


class Kinematics:
    """Link poses (B, L, 4, 4) for joint vectors (B, n) in config order.

    `links` picks and orders the returned links (default: every link of the
    URDF in document order). For a hand alone, `wrist` (B, 4, 4) is the pose
    of the hand's root link (6-DoF floating wrist); for an arm + hand it is
    the pose of the arm base (default identity: link poses in `base`).
    """

    def __init__(
        self,
        assembly: Assembly,
        links: Sequence[str] | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ):
        self.assembly = assembly
        self.chain = pk.build_chain_from_urdf(assembly.urdf(visuals=False).encode()).to(dtype=dtype, device=device)
        self.joint_names = assembly.joint_names
        pk_names = self.chain.get_joint_parameter_names()
        if sorted(pk_names) != sorted(self.joint_names):
            raise ValueError(f"{assembly.name}: URDF joints {pk_names} != config joints {self.joint_names}")
        self._config_to_chain = torch.tensor([self.joint_names.index(n) for n in pk_names], device=device)
        known = self.chain.get_frame_names(exclude_fixed=False)
        self.link_names = list(links) if links is not None else [n for n in assembly_link_names(assembly) if n in known]
        unknown = [n for n in self.link_names if n not in known]
        if unknown:
            raise KeyError(f"{assembly.name} has no links {unknown}")
        self._frames = self.chain.get_frame_indices(*self.link_names).to(device)
        self.dtype, self.device = dtype, torch.device(device)
        joints = assembly.joints
        self.lower = torch.tensor([j.lower for j in joints], dtype=dtype, device=device)
        self.upper = torch.tensor([j.upper for j in joints], dtype=dtype, device=device)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def link_index(self, name: str) -> int:
        return self.link_names.index(name)

    def forward(self, q: torch.Tensor, wrist: torch.Tensor | None = None) -> torch.Tensor:
        if q.ndim != 2 or q.shape[1] != self.dof:
            raise ValueError(f"expected joints of shape (B, {self.dof}) in order {self.joint_names}, got {tuple(q.shape)}")
        poses = self.chain.forward_kinematics_tensor(q[:, self._config_to_chain])[self._frames]  # (L, B, 4, 4)
        poses = poses.transpose(0, 1)
        if wrist is not None:
            poses = wrist.unsqueeze(1) @ poses
        return poses

    def clamp(self, q: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(q, self.upper), self.lower)

    def random_joints(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        u = torch.rand(batch, self.dof, generator=generator, dtype=self.dtype, device="cpu").to(self.device)
        return self.lower + u * (self.upper - self.lower)


def assembly_link_names(assembly: Assembly) -> list[str]:
    return [name for part in assembly.parts for name in part.link_names]


def pose_matrix(translation: torch.Tensor, axis_angle: torch.Tensor) -> torch.Tensor:
    """(B, 3) translation + (B, 3) axis-angle -> (B, 4, 4)."""
    out = torch.zeros(*translation.shape[:-1], 4, 4, dtype=translation.dtype, device=translation.device)
    out[..., :3, :3] = quaternion_to_matrix(axis_angle_to_quaternion(axis_angle))
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out
