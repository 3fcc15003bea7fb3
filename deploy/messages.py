"""Typed messages exchanged between nodes. Every message carries a timestamp
(Unix nanoseconds) and a frame id (REP-103 frames: metres, radians)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class JointState:
    """Measured state of named joints (radians, rad/s, N m for revolute joints)."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    faults: tuple[str, ...] = field(default_factory=tuple)
    """Active device faults by name; empty when healthy."""


@dataclass(frozen=True)
class JointTargets:
    """Position targets for named joints (radians)."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: np.ndarray
