"""Jerk-limited joint trajectories with Ruckig, for all arm + hand joints at once
(phase-synchronised: every joint arrives together, and from rest to rest they
move along the straight line in joint space, so a plan's path can be checked
by sampling that line), with the velocity, acceleration and jerk limits of the
robot config.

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
from ruckig import InputParameter, OutputParameter, Result, Ruckig, Synchronization, Trajectory

from core.robots.limits import JointLimits


class TrajectoryError(ValueError):
    """Ruckig refused the input (a target outside the position limits, an invalid limit)."""


@dataclass(frozen=True)
class TrajectoryState:
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    finished: bool


def _check_target(limits: JointLimits, target) -> np.ndarray:
    target = np.asarray(target, dtype=float)
    n = len(limits.names)
    if target.shape != (n,) or not np.isfinite(target).all():
        raise TrajectoryError(f"target must be {n} finite joint values, got {target!r}")
    outside = (target < limits.lower) | (target > limits.upper)
    if outside.any():
        raise TrajectoryError(f"targets outside the position limits for joints {[limits.names[i] for i in np.flatnonzero(outside)]}")
    return target


def _input(limits: JointLimits, position, target) -> InputParameter:
    """At rest at `position`, heading for `target`, with every limit set."""
    n = len(limits.names)
    inp = InputParameter(n)
    inp.current_position = list(map(float, position))
    inp.current_velocity = [0.0] * n
    inp.current_acceleration = [0.0] * n
    inp.target_position = list(map(float, target))
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    inp.min_position = limits.lower.tolist()
    inp.max_position = limits.upper.tolist()
    inp.synchronization = Synchronization.Phase  # Ruckig falls back to time synchronisation where it cannot
    return inp


def plan(limits: JointLimits, start: np.ndarray, goal: np.ndarray) -> Trajectory:
    """A rest-to-rest, time-optimal, phase-synchronised trajectory (`.duration`, `.at_time(t)`)."""
    n = len(limits.names)
    trajectory = Trajectory(n)
    result = Ruckig(n).calculate(_input(limits, start, _check_target(limits, goal)), trajectory)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"Ruckig failed: {result}")
    return trajectory


class OnlineTrajectory:
    def __init__(self, limits: JointLimits, control_dt: float, start: np.ndarray):
        if control_dt <= 0:
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        self.limits, self.dt = limits, control_dt
        n = len(limits.names)
        start = _check_target(limits, start)
        self._otg = Ruckig(n, control_dt)
        self._out = OutputParameter(n)
        # one input, kept across cycles: Ruckig recalculates only when the target changes
        self._input = _input(limits, start, start)
        self._state = TrajectoryState(start.copy(), np.zeros(n), np.zeros(n), True)
        self.target = start.copy()

    @property
    def state(self) -> TrajectoryState:
        return self._state

    def set_target(self, target: np.ndarray, speed: float = 1.0, velocity: np.ndarray | None = None,
                   synchronised: bool = True) -> None:
        """Re-plan towards `target` from the current motion state (continuous in position, velocity, acceleration),
        at `speed` (0-1] of the velocity limits (a slow lift), arriving at rest or, for a target that moves (a
        plan following a moving object, re-targeted every cycle), at its `velocity` (capped at 90 % of the
        speed's limits): a target approached to rest is trailed by the distance it takes to brake. Not
        `synchronised`, each joint goes on its own time-optimal way: an arm following a moving object while
        the fingers close is not held back to the fingers' pace."""
        if not 0.0 < speed <= 1.0:
            raise TrajectoryError(f"speed must be in (0, 1], got {speed}")
        self.target = _check_target(self.limits, target).copy()
        self._input.target_position = self.target.tolist()
        self._input.max_velocity = (speed * self.limits.velocity).tolist()
        self._input.synchronization = Synchronization.Phase if synchronised else Synchronization.No
        if velocity is None:
            self._input.target_velocity = [0.0] * len(self.target)
        else:
            cap = 0.9 * speed * self.limits.velocity
            self._input.target_velocity = np.clip(np.asarray(velocity, dtype=float), -cap, cap).tolist()

    def path_ahead(self, step: float) -> list[np.ndarray]:
        """The positions the trajectory passes through from now to its target, `step` s apart, the target's
        arrival last (as last calculated: a target set since counts from the next `step()`). Ends checked
        alone miss a path that bulges out between them, or a stop that overshoots."""
        trajectory, now = self._out.trajectory, self._out.time
        times = list(np.arange(now + step, trajectory.duration, step)) + [trajectory.duration]
        return [np.array(trajectory.at_time(t)[0]) for t in times if t > now]

    def come_to_rest(self) -> None:
        """Keep the target, but arrive there at rest, all joints together (a target that stopped moving)."""
        self._input.target_velocity = [0.0] * len(self.target)
        self._input.synchronization = Synchronization.Phase

    def step(self) -> TrajectoryState:
        """Advance one control period."""
        result = self._otg.update(self._input, self._out)
        if result not in (Result.Working, Result.Finished):
            raise TrajectoryError(f"Ruckig failed: {result}")
        self._out.pass_to_input(self._input)
        self._state = TrajectoryState(np.array(self._out.new_position), np.array(self._out.new_velocity),
                                      np.array(self._out.new_acceleration), result == Result.Finished)
        return self._state

    def stop(self) -> None:
        """Brake to rest where possible: re-target the current position (jerk-limited, not a jump)."""
        self.set_target(np.clip(self._state.position, self.limits.lower, self.limits.upper))
