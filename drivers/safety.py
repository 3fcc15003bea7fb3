"""Safety limits enforced in the driver layer, independent of the planner."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from deploy.messages import JointTargets
from planner.robots.config import RobotConfig


class CommandError(ValueError):
    """A command that cannot be sent safely (unknown joint, NaN)."""


@dataclass(frozen=True)
class JointLimits:
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> "JointLimits":
        return cls(tuple(cfg.joint_names), np.array([j.lower for j in cfg.joints]), np.array([j.upper for j in cfg.joints]))

    def clamp(self, targets: JointTargets) -> JointTargets:
        """Targets for a subset of joints, by name, clamped into the position limits."""
        unknown = [n for n in targets.names if n not in self.names]
        if unknown:
            raise CommandError(f"unknown joints {unknown} (driver joints: {list(self.names)})")
        position = np.asarray(targets.position, dtype=float)
        if position.shape != (len(targets.names),):
            raise CommandError(f"{len(targets.names)} joint names but positions of shape {position.shape}")
        if not np.isfinite(position).all():
            bad = [n for n, v in zip(targets.names, position) if not np.isfinite(v)]
            raise CommandError(f"non-finite targets for joints {bad}; nothing sent")
        idx = [self.names.index(n) for n in targets.names]
        return replace(targets, position=np.clip(position, self.lower[idx], self.upper[idx]))
