"""Object motion scripts for closed-loop grasping tests (T(R,O) Sec. IV-E):
every `interval` seconds for `steps` steps the object either moves at a
constant velocity or takes a random perturbation step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class ConstantVelocity:
    velocity: tuple[float, float, float] = (0.05, 0.0, 0.0)  # m/s (5 cm/s)
    interval: float = 0.25  # s
    steps: int = 30

    def poses(self, start: np.ndarray, seed: int = 0) -> list[np.ndarray]:
        """Object poses (4x4, base frame) at t = 0, interval, ..., steps * interval."""
        out = []
        for k in range(self.steps + 1):
            pose = start.copy()
            pose[:3, 3] += np.asarray(self.velocity) * self.interval * k
            out.append(pose)
        return out


@dataclass(frozen=True)
class RandomPerturbation:
    max_translation: float = 0.0125  # m per step
    max_rotation_deg: float = 30.0  # per step
    interval: float = 0.25
    steps: int = 30

    def poses(self, start: np.ndarray, seed: int = 0) -> list[np.ndarray]:
        """Each step: a translation uniform in the ball of max_translation and a
        rotation about a uniformly random axis by an angle uniform in [0, max],
        applied about the object's own centre."""
        rng = np.random.default_rng(seed)
        out, pose = [start.copy()], start.copy()
        for _ in range(self.steps):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            shift = direction * self.max_translation * rng.uniform() ** (1 / 3)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            turn = Rotation.from_rotvec(axis * np.radians(self.max_rotation_deg) * rng.uniform()).as_matrix()
            pose = pose.copy()
            pose[:3, :3] = turn @ pose[:3, :3]
            pose[:3, 3] += shift
            out.append(pose)
        return out
