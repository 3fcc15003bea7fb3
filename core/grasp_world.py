"""The contract between a grasp run and the world it runs in: an arm + hand and one object on a table,
stepped by the caller. The motion domain's lift check (planner.motion.lift_check) drives any such world;
the twin (sim_twin.grasp_world) is one, a physics model of the cell is another. The caller wires the two
together, so neither domain imports the other."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from core.objects import ObjectShape


class GraspWorld(Protocol):
    def qpos(self) -> np.ndarray:
        """Whole-body joint positions (rad), in the assembly's joint order."""

    def object_pose(self) -> np.ndarray:
        """4x4 pose of the object in the base frame."""

    def command(self, q: np.ndarray) -> None:
        """Whole-body joint targets, through the drivers' guards (core.safety.CommandError when refused)."""

    def step(self, seconds: float) -> None:
        """Advance the world by one control cycle of `seconds`."""


GraspWorlds = Callable[[ObjectShape, tuple[float, float], float, "np.ndarray | None"], GraspWorld]
"""(object, its place on the table (x, y) in the base frame, its turn about z, the whole-body start
configuration or None for the robot's home) -> a fresh world with the object at rest there."""
