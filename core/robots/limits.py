"""Joint limits of a robot or an assembly, as arrays in joint order: what the
trajectory generator plans within and the driver layer enforces."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointLimits:
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    """rad/s"""
    acceleration: np.ndarray
    """rad/s^2"""
    jerk: np.ndarray
    """rad/s^3"""

    @classmethod
    def from_joints(cls, joints: Sequence) -> JointLimits:
        """From JointConfig entries (`RobotConfig.joints`, or an Assembly's `joints`)."""
        def column(k: str) -> np.ndarray:
            return np.array([getattr(j, k) for j in joints], dtype=float)

        return cls(tuple(j.name for j in joints), column("lower"), column("upper"), column("velocity"),
                   column("acceleration"), column("jerk"))

    def index(self, names: Sequence[str]) -> list[int]:
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise KeyError(f"unknown joints {unknown} (joints: {list(self.names)})")
        return [self.names.index(n) for n in names]

    def scaled(self, factor: float) -> JointLimits:
        """Slower motion (a lift, a cautious first run): velocity x f, acceleration x f^2, jerk x f^3."""
        if not 0.0 < factor <= 1.0:
            raise ValueError(f"speed factor must be in (0, 1], got {factor}")
        return JointLimits(self.names, self.lower, self.upper, self.velocity * factor,
                           self.acceleration * factor ** 2, self.jerk * factor ** 3)
