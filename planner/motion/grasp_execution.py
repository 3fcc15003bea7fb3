"""Grasp execution: the plan (pre-grasp, grasp, lift configurations from the
whole-body IK) and a small, explicit state machine that runs it through the
online trajectory at control rate:

    approach -> pregrasp -> grasp -> close -> lift -> verify -> done
                                       any failure -> retreat -> failed
                                       any fault -> aborted (hold)

Every transition is recorded with its time and reason (the graph publishes
them on /status, so they are in the run log).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from planner.motion.trajectory import OnlineTrajectory
from planner.motion.whole_body_ik import IKResult, IKTarget, WholeBodyIK
from planner.robots.hand_model import flexing_joints


@dataclass(frozen=True)
class GraspPlanConfig:
    backoff: float = 0.08
    """m: the pre-grasp palm, backed off against the approach direction."""
    open_fraction: float = 0.5
    """Pre-shape: the grasp's hand joints opened this fraction of the way to the hand's home (open) pose;
    a fully open hand at the grasp pose would sweep through the object."""
    squeeze: float = 0.3
    """rad beyond the grasp joints, flexing the fingers further (the finger-flexion joints only)."""
    lift_height: float = 0.10


@dataclass(frozen=True)
class GraspPlan:
    """Whole-body configurations, in the order they are executed."""

    pregrasp: np.ndarray
    """Palm backed off, hand in the open pre-shape."""
    reach: np.ndarray
    """Arm at the grasp, hand still open: fingers close only once the palm is there."""
    closed: np.ndarray
    """Arm at the grasp, hand at the grasp joints plus the squeeze."""
    lift: np.ndarray
    solves: dict[str, IKResult]


class PlanningError(RuntimeError):
    def __init__(self, stage: str, result: IKResult):
        self.stage, self.result = stage, result
        super().__init__(f"{stage}: {result.reason}")


def approach_direction(ik: WholeBodyIK, palm_pose: np.ndarray) -> np.ndarray:
    """Unit vector (base frame) from the palm towards the object: the palm's palmar side."""
    contact = ik.assembly.hand.config.contact
    axis = np.asarray(contact.links.get(ik.assembly.palm_link, (0.0, 0.0, -1.0)) if contact else (0.0, 0.0, -1.0))
    direction = palm_pose[:3, :3] @ axis
    return direction / np.linalg.norm(direction)


def hand_target(ik: WholeBodyIK, palm_pose: np.ndarray, hand_q: np.ndarray) -> IKTarget:
    """Palm at `palm_pose` with the fingers at `hand_q`: link targets by hand FK relative to the palm."""
    q = ik.home.copy()
    hand_idx = [ik.joint_names.index(n) for n in ik.hand_joints]
    q[hand_idx] = hand_q
    links = [l for l in ik.assembly.hand.link_names if l != ik.assembly.palm_link]
    frames = ik.forward(q, [ik.assembly.palm_link, *links])
    palm_inv = np.linalg.inv(frames[ik.assembly.palm_link])
    return IKTarget(palm_pose, {l: (palm_pose @ palm_inv @ frames[l])[:3, 3] for l in links}, np.asarray(hand_q))


def plan_grasp(ik: WholeBodyIK, grasp: IKTarget, current: np.ndarray, config: GraspPlanConfig = GraspPlanConfig()) -> GraspPlan:
    """Solve grasp, pre-grasp and lift; raises PlanningError naming the stage that failed."""
    if grasp.hand_joints is None:
        raise ValueError("a grasp to execute needs its hand joints")
    home_hand = ik.home[[ik.joint_names.index(n) for n in ik.hand_joints]]
    preshape = grasp.hand_joints + config.open_fraction * (home_hand - grasp.hand_joints)
    solves = {}
    solves["grasp"] = ik.solve(grasp, current)
    if not solves["grasp"].converged:
        raise PlanningError("grasp", solves["grasp"])
    pre_palm = np.asarray(grasp.palm, dtype=float).copy()
    pre_palm[:3, 3] -= config.backoff * approach_direction(ik, pre_palm)
    solves["pregrasp"] = ik.solve(hand_target(ik, pre_palm, preshape), solves["grasp"].joints)
    if not solves["pregrasp"].converged:
        raise PlanningError("pregrasp", solves["pregrasp"])
    hand_idx = np.array([ik.joint_names.index(n) for n in ik.hand_joints])
    # the squeeze flexes the fingers further; side-to-side joints keep the grasp's values (squeezing them
    # "towards the grasp from the pre-shape" swung them sideways off the object)
    closing = flexing_joints(ik.lower[hand_idx], ik.upper[hand_idx], home_hand).astype(float)
    closed = solves["grasp"].joints.copy()
    closed[hand_idx] = np.clip(closed[hand_idx] + config.squeeze * closing, ik.lower[hand_idx], ik.upper[hand_idx])
    lift_palm = np.asarray(grasp.palm, dtype=float).copy()
    lift_palm[2, 3] += config.lift_height
    solves["lift"] = ik.solve(hand_target(ik, lift_palm, closed[hand_idx]), solves["grasp"].joints)
    if not solves["lift"].converged:
        raise PlanningError("lift", solves["lift"])
    lift = solves["lift"].joints.copy()
    lift[hand_idx] = closed[hand_idx]
    pregrasp = solves["pregrasp"].joints.copy()
    pregrasp[hand_idx] = preshape
    reach = solves["grasp"].joints.copy()
    reach[hand_idx] = preshape
    return GraspPlan(pregrasp, reach, closed, lift, solves)


class Phase(str, Enum):
    IDLE = "idle"
    APPROACH = "approach"
    GRASP = "grasp"
    CLOSE = "close"
    LIFT = "lift"
    VERIFY = "verify"
    DONE = "done"
    RETREAT = "retreat"
    FAILED = "failed"
    ABORTED = "aborted"


TERMINAL = (Phase.DONE, Phase.FAILED, Phase.ABORTED)


@dataclass(frozen=True)
class Transition:
    time_s: float
    source: Phase
    target: Phase
    reason: str


@dataclass(frozen=True)
class ExecutionConfig:
    arm_tolerance: float = 0.02
    """rad: a motion phase ends when the trajectory is done and the arm is this close."""
    close_seconds: float = 1.0
    """Time for the fingers to close and the squeeze to build up."""
    settle_seconds: float = 0.5
    phase_timeout: float = 15.0
    min_rise_fraction: float = 0.5
    """The object must rise by this fraction of the lift height (or the grasp is lost)."""


class GraspExecutor:
    """One grasp. Call `update` once per control cycle with the measured state; it
    returns the joint targets to send."""

    def __init__(self, plan: GraspPlan, trajectory: OnlineTrajectory, arm_joints: int, lift_height: float,
                 config: ExecutionConfig = ExecutionConfig()):
        self.plan, self.trajectory, self.config = plan, trajectory, config
        self.arm = slice(0, arm_joints)
        self.lift_height = lift_height
        self.phase = Phase.IDLE
        self.transitions: list[Transition] = []
        self._entered = 0.0
        self._object_start: float | None = None

    def _go(self, now: float, phase: Phase, reason: str, target: np.ndarray | None = None) -> None:
        self.transitions.append(Transition(now, self.phase, phase, reason))
        self.phase, self._entered = phase, now
        if target is not None:
            self.trajectory.set_target(target)
        elif phase in (Phase.ABORTED,):
            self.trajectory.stop()

    def start(self, now: float, object_height: float | None = None) -> None:
        self._object_start = object_height
        self._go(now, Phase.APPROACH, "start: to the pre-grasp", self.plan.pregrasp)

    def _arrived(self, measured: np.ndarray) -> bool:
        s = self.trajectory.state
        return s.finished and float(np.abs(measured[self.arm] - self.trajectory.target[self.arm]).max()) < self.config.arm_tolerance

    def update(self, now: float, measured: np.ndarray, object_height: float | None = None,
               fault: str = "") -> np.ndarray:
        if fault and self.phase not in TERMINAL:
            self._go(now, Phase.ABORTED, f"fault: {fault}")
        state = self.trajectory.step()
        if self.phase in TERMINAL or self.phase == Phase.IDLE:
            return state.position
        elapsed = now - self._entered
        if elapsed > self.config.phase_timeout and self.phase != Phase.RETREAT:
            self._go(now, Phase.RETREAT, f"{self.phase.value} timed out after {elapsed:.1f} s", self.plan.pregrasp)
            return state.position
        if self.phase == Phase.APPROACH and self._arrived(measured):
            self._go(now, Phase.GRASP, "at the pre-grasp", self.plan.reach)
        elif self.phase == Phase.GRASP and self._arrived(measured):
            self._go(now, Phase.CLOSE, "at the grasp pose: closing", self.plan.closed)
        elif self.phase == Phase.CLOSE and state.finished and elapsed >= self.config.close_seconds:
            self._go(now, Phase.LIFT, "closed: lifting", self.plan.lift)
        elif self.phase == Phase.LIFT and self._arrived(measured):
            self._go(now, Phase.VERIFY, "lifted: verifying")
        elif self.phase == Phase.VERIFY and elapsed >= self.config.settle_seconds:
            if object_height is None or self._object_start is None:
                self._go(now, Phase.DONE, "lifted (no object height to verify)")
            else:
                rise = object_height - self._object_start
                if rise >= self.config.min_rise_fraction * self.lift_height:
                    self._go(now, Phase.DONE, f"object rose {rise * 100:.1f} cm with the hand")
                else:
                    self._go(now, Phase.RETREAT, f"object rose only {rise * 100:.1f} cm: grasp lost", self.plan.pregrasp)
        elif self.phase == Phase.RETREAT and self._arrived(measured):
            self._go(now, Phase.FAILED, "retreated")
        return self.trajectory.state.position
