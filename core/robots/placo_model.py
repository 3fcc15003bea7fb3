"""The whole-body PlaCo model (`placo.RobotWrapper`) of an assembly, built from
the same composed URDF as the torch kinematics; joints set and read by name.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import placo

from core.robots.description import Assembly


class WholeBodyModel:
    """PlaCo always adds a floating base; it is pinned at the identity, so frame
    poses are in the assembly's root frame (`base` for an arm + hand)."""

    def __init__(self, assembly: Assembly, collision_pairs: Sequence[tuple[str, str]] = (), urdf: str | None = None):
        """`collision_pairs`: the link pairs whose distances PlaCo computes (none: no collision checking).
        `urdf`: the assembly's URDF as a planner prepared it (e.g. with the table and box collisions:
        planner.motion.whole_body_ik); default: the assembly's own, without visuals."""
        self.assembly = assembly
        self.joint_names = assembly.joint_names
        # loaded without PlaCo's default of every pair, which it checks at the all-zero pose and reports
        # (every neighbouring link, the hand in the table): the pairs given are the ones that matter
        self.robot = placo.RobotWrapper("", placo.Flags.ignore_collisions,
                                        urdf if urdf is not None else assembly.urdf(visuals=False))
        if collision_pairs:
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "pairs.json"
                path.write_text(json.dumps([list(p) for p in collision_pairs]))
                self.robot.load_collision_pairs(str(path))
        missing = set(self.joint_names) - set(self.robot.joint_names())
        if missing:
            raise ValueError(f"PlaCo model of {assembly.name} lacks joints {sorted(missing)}")
        self.robot.set_T_world_fbase(np.eye(4))
        self.set_joints(assembly.home())

    def set_joints(self, q: Sequence[float]) -> None:
        if len(q) != len(self.joint_names):
            raise ValueError(f"expected {len(self.joint_names)} joints in order {self.joint_names}, got {len(q)}")
        for name, value in zip(self.joint_names, q):
            self.robot.set_joint(name, float(value))
        self.robot.update_kinematics()

    def joints(self) -> np.ndarray:
        return np.array([self.robot.get_joint(n) for n in self.joint_names])

    def frame_pose(self, frame: str) -> np.ndarray:
        """4x4 pose of a link frame in the root frame."""
        return np.asarray(self.robot.get_T_world_frame(frame))
