"""Pose helpers shared by every layer: one way to turn a URDF-style xyz + rpy into a 4x4 transform."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation


def pose_from_xyz_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """4x4 homogeneous transform: translation xyz (m), then fixed-axis roll, pitch, yaw (rad) about x, y, z
    (URDF's convention, REP-103)."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in rpy]).as_matrix()
    pose[:3, 3] = [float(v) for v in xyz]
    return pose
