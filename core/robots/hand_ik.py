"""Batched hand IK: link poses (what T(R,O) predicts) -> wrist pose + joints.

The palm is rigid with the hand root, so the wrist follows in closed form from
the palm's target. The joints then come from damped least squares
(Levenberg-Marquardt) on position residuals of three points per link (its
surface centroid and two spread surface points), so link orientations count
without angle errors that wrap at pi; restarts and an Adam polish handle the
rare local minimum. Jacobians are analytic: for a revolute
joint with world axis a through o, a point p it moves has dp/dq = a x (p - o).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import torch

from core.pointcloud import farthest_point_indices
from core.robots.hand_model import HandModel
from core.robots.kinematics import Kinematics


@dataclass(frozen=True)
class HandIKConfig:
    iterations: int = 10
    damping: float = 1e-4  # LM damping on J^T J (m^2)
    restart_above: float = 1e-3
    """Grasps whose worst link error (m) stays above this restart from the home
    pose, then from other points of the joint ranges, keeping the best solution
    (a single start can stall the LEAP thumb in a local minimum); those still
    stuck get `polish_iterations` of Adam on the full pose residual."""
    polish_iterations: int = 200


@dataclass(frozen=True)
class HandIKResult:
    wrist: torch.Tensor  # (B, 4, 4) hand root pose
    joints: torch.Tensor  # (B, n) config order
    position_error: torch.Tensor  # (B,) worst link-origin error, m


class HandIK:
    def __init__(self, model: HandModel, config: HandIKConfig = HandIKConfig()):
        self.model, self.config = model, config
        assembly = model.kinematics.assembly
        dtype, device = model.dtype, model.device
        # FK over every link, so each joint's child frame (its axis and origin) is available
        self.kin = Kinematics(assembly, dtype=dtype, device=device)
        root = ET.fromstring(assembly.urdf(visuals=False))
        joints = {j.get("name"): j for j in root.findall("joint")}
        self._child = torch.tensor([self.kin.link_index(joints[n].find("child").get("link")) for n in self.kin.joint_names])
        self._axis = torch.tensor([[float(v) for v in joints[n].find("axis").get("xyz").split()] for n in self.kin.joint_names],
                                  dtype=dtype, device=device)
        self._body = torch.tensor([self.kin.link_index(n) for n in model.link_names])
        keys = []
        for i in range(len(model.link_names)):
            pts = model.link_points[i].cpu().numpy()
            spread = pts[farthest_point_indices(pts, 2)]
            keys.append(np.concatenate([pts.mean(0, keepdims=True), spread]))
        self._keys = torch.as_tensor(np.stack(keys), dtype=dtype, device=device)  # (L, 3, 3) link frames
        # which joints move which body link: (n, L)
        moved = torch.zeros(len(self.kin.joint_names), len(model.link_names), dtype=dtype, device=device)
        for j, name in enumerate(self.kin.joint_names):
            for link in assembly.moved_links(name):
                if link in model.link_names:
                    moved[j, model.link_names.index(link)] = 1.0
        self._moved = moved
        palm = model.link_names.index(assembly.palm_link)
        zero = torch.zeros(1, self.kin.dof, dtype=dtype, device=device)
        self._palm = palm
        self._root_to_palm = model.link_poses(zero, torch.eye(4, dtype=dtype, device=device)[None])[0, palm]

    def _points(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, L, 4, 4) body-link poses -> (B, L, 3, 3) key points."""
        return torch.einsum("blij,lkj->blki", poses[..., :3, :3], self._keys) + poses[:, :, None, :3, 3]

    def solve(self, targets: torch.Tensor) -> HandIKResult:
        """targets: (B, L, 4, 4) poses of `model.link_names`."""
        model = self.model
        if targets.ndim != 4 or targets.shape[1:] != (len(model.link_names), 4, 4):
            raise ValueError(f"expected link poses (B, {len(model.link_names)}, 4, 4) for {model.link_names}")
        if not torch.isfinite(targets).all():
            raise ValueError("link poses contain NaN or inf")
        targets = targets.to(model.dtype)
        wrist = targets[:, self._palm] @ torch.linalg.inv(self._root_to_palm)
        goal = self._points(targets)  # (B, L, 3, 3)
        q = self._descend(((self.kin.lower + self.kin.upper) / 2).expand(len(targets), -1).clone(), wrist, goal)
        error = self._error(q, wrist, targets)
        home = torch.tensor(self.kin.assembly.home(), dtype=q.dtype, device=q.device)
        span = self.kin.upper - self.kin.lower
        for start in (home, self.kin.lower + 0.85 * span):
            retry = error > self.config.restart_above
            if not retry.any():
                break
            q2 = self._descend(start.expand(int(retry.sum()), -1).clone(), wrist[retry], goal[retry])
            error2 = self._error(q2, wrist[retry], targets[retry])
            better = error2 < error[retry]
            idx = retry.nonzero().squeeze(-1)[better]
            q[idx], error[idx] = q2[better], error2[better]
        stuck = error > self.config.restart_above
        if stuck.any():  # rare: Adam on the full pose residual gets out of the thumb's local minima
            q[stuck] = self._polish(q[stuck], wrist[stuck], targets[stuck])
            error[stuck] = self._error(q[stuck], wrist[stuck], targets[stuck])
        return HandIKResult(wrist=wrist, joints=q, position_error=error)

    def _polish(self, q: torch.Tensor, wrist: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        q = q.clone().requires_grad_()
        optimiser = torch.optim.Adam([q], lr=0.05)
        for _ in range(self.config.polish_iterations):
            poses = self.kin.forward(q, wrist)[:, self._body]
            loss = ((poses[..., :3, 3] - targets[..., :3, 3]).square().sum(-1)
                    + 0.01 * (poses[..., :3, :3] - targets[..., :3, :3]).square().sum((-1, -2))).sum()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            with torch.no_grad():
                q.copy_(self.kin.clamp(q))
        return self._descend(q.detach(), wrist, self._points(targets))

    def _error(self, q: torch.Tensor, wrist: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        poses = self.kin.forward(q, wrist)[:, self._body]
        return (poses[..., :3, 3] - targets[..., :3, 3]).norm(dim=-1).amax(-1)

    def _descend(self, q: torch.Tensor, wrist: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        batch, n = q.shape
        eye = torch.eye(n, dtype=q.dtype, device=q.device)
        for _ in range(self.config.iterations):
            poses = self.kin.forward(q, wrist)
            points = self._points(poses[:, self._body])  # (B, L, K, 3)
            residual = (points - goal).reshape(batch, -1)
            child = poses[:, self._child]  # (B, n, 4, 4)
            axis = (child[..., :3, :3] @ self._axis[..., None]).squeeze(-1)  # (B, n, 3)
            lever = points[:, None] - child[:, :, None, None, :3, 3]  # (B, n, L, K, 3)
            jac = torch.cross(axis[:, :, None, None].expand_as(lever), lever, dim=-1)
            jac = (jac * self._moved[None, :, :, None, None]).reshape(batch, n, -1).transpose(1, 2)  # (B, M, n)
            jtj = jac.transpose(1, 2) @ jac
            step = torch.linalg.solve(jtj + self.config.damping * eye, -(jac.transpose(1, 2) @ residual[..., None]))
            q = self.kin.clamp(q + step.squeeze(-1))
        return q


def solve_hand_ik(model: HandModel, targets: torch.Tensor, config: HandIKConfig = HandIKConfig()) -> HandIKResult:
    return HandIK(model, config).solve(targets)
