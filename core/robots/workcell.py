"""The robot's surroundings that planning and the twin must agree on: the
table the arm stands on (top at z = 0 of `base`) and the workspace box the
hand must stay inside."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Table:
    size: tuple[float, float, float] = (1.0, 1.2, 0.05)
    """x, y, thickness (m); the top is at z = 0 of the base frame."""
    center_xy: tuple[float, float] = (0.45, 0.0)

    def center(self) -> np.ndarray:
        return np.array([self.center_xy[0], self.center_xy[1], -self.size[2] / 2])


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box in the base frame that the palm must stay inside (m)."""

    lower: tuple[float, float, float] = (0.15, -0.6, 0.005)
    upper: tuple[float, float, float] = (0.85, 0.6, 0.8)

    def contains(self, point: np.ndarray) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= self.lower) and np.all(p <= self.upper))
