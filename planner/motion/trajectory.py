"""Jerk-limited joint trajectories with Ruckig, for all arm + hand joints at once
(time-synchronised: every joint arrives together), with the velocity,
acceleration and jerk limits of the robot config.

`OnlineTrajectory` is the control-rate loop: `set_target` at any time, `step`
once per cycle; a new target re-plans from the current position, velocity and
acceleration, so re-targeting mid-motion never jumps in velocity - the basis
of closed-loop grasping when the object moves. Point-to-point only: Ruckig's
intermediate waypoints need its cloud service, which a robot cell does not
reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, Trajectory

from planner.robots.limits import JointLimits


class TrajectoryError(ValueError):
    """Ruckig refused the input (a target outside the position limits, an invalid limit)."""


@dataclass(frozen=True)
class TrajectoryState:
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    finished: bool


def _input(limits: JointLimits, position, velocity, acceleration, target) -> InputParameter:
    n = len(limits.names)
    target = np.asarray(target, dtype=float)
    if target.shape != (n,) or not np.isfinite(target).all():
        raise TrajectoryError(f"target must be {n} finite joint values, got {target!r}")
    outside = [nm for nm, t, lo, hi in zip(limits.names, target, limits.lower, limits.upper) if not lo <= t <= hi]
    if outside:
        raise TrajectoryError(f"targets outside the position limits for joints {outside}")
    inp = InputParameter(n)
    inp.current_position = list(map(float, position))
    inp.current_velocity = list(map(float, velocity))
    inp.current_acceleration = list(map(float, acceleration))
    inp.target_position = list(map(float, target))
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(map(float, limits.velocity))
    inp.max_acceleration = list(map(float, limits.acceleration))
    inp.max_jerk = list(map(float, limits.jerk))
    inp.min_position = list(map(float, limits.lower))
    inp.max_position = list(map(float, limits.upper))
    return inp


def plan(limits: JointLimits, start: np.ndarray, goal: np.ndarray) -> Trajectory:
    """A rest-to-rest, time-optimal, synchronised trajectory (`.duration`, `.at_time(t)`)."""
    n = len(limits.names)
    trajectory = Trajectory(n)
    result = Ruckig(n).calculate(_input(limits, start, np.zeros(n), np.zeros(n), goal), trajectory)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"Ruckig failed: {result}")
    return trajectory


class OnlineTrajectory:
    def __init__(self, limits: JointLimits, control_dt: float, start: np.ndarray):
        if control_dt <= 0:
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        self.limits, self.dt = limits, control_dt
        n = len(limits.names)
        self._otg = Ruckig(n, control_dt)
        self._out = OutputParameter(n)
        start = np.asarray(start, dtype=float)
        self._state = TrajectoryState(start.copy(), np.zeros(n), np.zeros(n), True)
        self.target = start.copy()
        self._input: InputParameter | None = None

    @property
    def state(self) -> TrajectoryState:
        return self._state

    def set_target(self, target: np.ndarray) -> None:
        """Re-plan towards `target` from the current motion state (continuous in position, velocity, acceleration)."""
        s = self._state
        self._input = _input(self.limits, s.position, s.velocity, s.acceleration, target)
        self.target = np.asarray(target, dtype=float).copy()

    def step(self) -> TrajectoryState:
        """Advance one control period."""
        if self._input is None:
            return self._state
        result = self._otg.update(self._input, self._out)
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"Ruckig failed: {result}")
        self._state = TrajectoryState(np.array(self._out.new_position), np.array(self._out.new_velocity),
                                      np.array(self._out.new_acceleration), result == Result.Finished)
        self._out.pass_to_input(self._input)
        if result == Result.Finished:
            self._input = None
        return self._state

    def stop(self) -> None:
        """Brake to rest where possible: re-target the current position (jerk-limited, not a jump)."""
        s = self._state
        self.set_target(np.clip(s.position, self.limits.lower, self.limits.upper))
