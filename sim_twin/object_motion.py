"""Object motion for closed-loop grasping tests (T(R,O) Sec. IV-E): scripts
for the floating hand (every `interval` seconds for `steps` steps the object
either moves at a constant velocity or takes a random perturbation step), and
the whole twin's conveyor (sim_twin.scene.TwinScene.add_conveyor)."""

from __future__ import annotations

from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class Conveyor:
    """A kinematic tray under an object that moves at a constant velocity from `start_s` on (simulated time),
    carrying the object by friction until the hand lifts it off: the moving object of T(R,O)'s closed-loop
    test (Sec. IV-E, 5 cm/s) on the whole twin. The tray never stops: an object not picked is carried on
    out of the arm's reach. With nudges, the tray also takes a random step every `nudge_interval`: a shift
    in the table's plane of up to `nudge_translation` and a turn about the vertical of up to
    `nudge_rotation_deg`, each run smoothly over its interval - T(R,O)'s random-perturbation case as an object
    on a table can take it (the floating hand's version turns about any axis and teleports; a solid on a
    table that did so would fall over, and no camera sees an object jump)."""

    velocity: tuple[float, float] = (0.0, 0.05)
    """m/s along the base frame's x and y (the tray stays on the table)."""
    start_s: float = 0.0
    size: tuple[float, float] = (0.3, 0.3)
    """m: the tray's footprint (x, y), centred under the object."""
    nudge_translation: float = 0.0
    """m: the largest shift of one nudge (uniform in the disc); 0 with no turn: no nudges."""
    nudge_rotation_deg: float = 0.0
    """The largest turn of one nudge (uniform in +-this)."""
    nudge_interval: float = 0.25
    """s per nudge (T(R,O): one perturbation per 0.25 s step)."""
    seed: int = 0
    _drawn: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    """The nudges drawn so far: the tray is posed every physics step."""

    def __post_init__(self):
        if self.nudge_translation < 0 or self.nudge_rotation_deg < 0 or self.nudge_interval <= 0:
            raise ValueError(f"nudges need a shift and turn >= 0 and an interval > 0, got {self.nudge_translation}, "
                             f"{self.nudge_rotation_deg}, {self.nudge_interval}")

    def tray_offset(self, t: float) -> tuple[np.ndarray, float]:
        """((x, y) m, yaw rad): how far the tray has moved and turned from its start at simulated time `t`."""
        moving = max(0.0, t - self.start_s)
        shift = moving * np.asarray(self.velocity, dtype=float)
        if not (self.nudge_translation or self.nudge_rotation_deg):
            return shift, 0.0
        steps, phase = divmod(moving / self.nudge_interval, 1.0)
        nudges = self._nudges(int(steps) + 1)
        done = nudges[: int(steps)].sum(axis=0) + nudges[int(steps)] * phase * phase * (3 - 2 * phase)  # smoothstep
        return shift + done[:2], float(done[2])

    def _nudges(self, count: int) -> np.ndarray:
        """(at least count, 3) nudges (dx, dy, dyaw), the same first rows however many are drawn (seeded; the
        random stream is drawn a nudge at a time); drawn anew only when more than twice as many are needed."""
        drawn = self._drawn.get("nudges", np.zeros((0, 3)))
        if len(drawn) < count:
            u = np.random.default_rng(self.seed).uniform(size=(max(count, 2 * len(drawn), 64), 3))
            angle, radius = 2 * np.pi * u[:, 0], self.nudge_translation * np.sqrt(u[:, 1])
            turn = np.radians(self.nudge_rotation_deg) * (2 * u[:, 2] - 1)
            self._drawn["nudges"] = drawn = np.stack([radius * np.cos(angle), radius * np.sin(angle), turn], axis=1)
        return drawn
