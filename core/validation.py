"""The contract between grasp data generation (planner.grasp_data.pipeline) and the judge it is given (the
twin's harness, sim_twin.evaluate.RefiningValidator): the generator never imports the simulator."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Verdict:
    """What a validator returns for one candidate (after its own refinement)."""

    success: bool
    wrist_pose: np.ndarray
    joints: np.ndarray  # config order
    penetration: float
    squeeze_drift: float
    displacement: dict[str, float]


Validator = Callable[[str, np.ndarray, np.ndarray], Verdict]
"""(object_id, wrist_pose (4, 4), joints (n,)) -> Verdict."""
