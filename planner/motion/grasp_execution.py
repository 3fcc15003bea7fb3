"""Grasp execution: the plan (pre-grasp, grasp, lift and retreat
configurations from the whole-body IK) and a small, explicit state machine
that runs it through the online trajectory at control rate:

    approach (to the pre-grasp) -> grasp (in along the approach direction)
      -> close (until enough fingers are blocked by the object, then squeeze)
      -> lift (slowly) -> hold (the fingers still blocked for hold_seconds) -> done
    a failure after contact -> retreat (hand open, backed off and raised)
      -> return (to where the attempt started) -> failed
    any fault -> aborted (hold)

Whether the hand holds the object is judged by the hand itself, as a
current-limited hand reports it: a flexing joint held well short of its
target is blocked by something: a grasp needs blocked joints on `min_fingers`
fingers at the close, the thumb among them, and keeps at least `hold_fingers`
blocked through the lift and the hold. (Vision is
occluded by the hand exactly then: in the twin the tracked height after the
lift was off by up to 9 cm.) A grasp that loses its blocked fingers slipped.

Every transition is recorded with its time and reason (the graph publishes
them on /status, so they are in the run log), and a failed attempt names its
cause (`GraspExecutor.failure`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from core.robots.hand_model import flexing_joints
from planner.motion.config import ExecutionConfig, GraspPlanConfig
from planner.motion.trajectory import OnlineTrajectory
from planner.motion.whole_body_ik import IKResult, IKTarget, WholeBodyIK


@dataclass(frozen=True)
class GraspPlan:
    """Whole-body configurations, in the order they are executed."""

    start: np.ndarray
    """Where the attempt starts (and a failed one returns to)."""
    pregrasp: np.ndarray
    """Palm backed off, hand in the open pre-shape."""
    reach: np.ndarray
    """Arm at the grasp, hand still open: fingers close only once the palm is there."""
    closed: np.ndarray
    """Arm at the grasp, hand at the grasp joints plus the squeeze."""
    lift: np.ndarray
    retreat: np.ndarray
    """Palm backed off and raised by the lift height, hand in the pre-shape: clear of a dropped object."""
    solves: dict[str, IKResult]
    lift_height: float
    """m the lift raises the palm (the plan's config)."""
    approach_via: np.ndarray | None = None
    """Passed on the way to the pre-grasp when the straight path there is not clear (the retreat pose: the
    pre-grasp raised by the lift height); None: straight to the pre-grasp."""
    depart: np.ndarray | None = None
    """Passed first when the hand starts near the object (the start with the palm raised by the depart height,
    straight up): the way on from there is clear of it; None: on from the start."""

    def approach_waypoints(self) -> list[tuple[str, np.ndarray]]:
        """(name, configuration) the approach passes through in order, the pre-grasp last."""
        named = (("depart", self.depart), ("via", self.approach_via), ("pregrasp", self.pregrasp))
        return [(name, q) for name, q in named if q is not None]

    def legs(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The straight joint-space segments the attempt moves along (phase-synchronised trajectories), named by
        where they end, the return to the start after a failure included."""
        names, approach = zip(*self.approach_waypoints())
        points = [self.start, *approach, self.reach, self.closed, self.lift, self.retreat, self.start]
        names = [*names, "reach", "closed", "lift", "retreat", "return"]
        return [(name, a, b) for name, a, b in zip(names, points[:-1], points[1:])]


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
    retreat_palm = pre_palm.copy()
    retreat_palm[2, 3] += config.lift_height
    solves["retreat"] = ik.solve(hand_target(ik, retreat_palm, preshape), solves["lift"].joints)
    if not solves["retreat"].converged:
        raise PlanningError("retreat", solves["retreat"])
    retreat = solves["retreat"].joints.copy()
    retreat[hand_idx] = preshape
    pregrasp = solves["pregrasp"].joints.copy()
    pregrasp[hand_idx] = preshape
    reach = solves["grasp"].joints.copy()
    reach[hand_idx] = preshape
    return GraspPlan(np.asarray(current, dtype=float).copy(), pregrasp, reach, closed, lift, retreat, solves,
                     config.lift_height)


def blocked_leg(plan: GraspPlan, joint_names, check, clearance=None, step: float = 0.05,
                min_clearance: float = 0.0) -> str:
    """Why the plan's path would be refused or collide, or "": each straight leg (`GraspPlan.legs`) sampled at
    most `step` rad apart, every sample checked by the drivers' workspace check (`check`: joint name ->
    position -> "" or why; core.safety.palm_workspace_check) and, with `clearance` (configuration -> m,
    e.g. the whole-body IK's distance to the table and between links), kept `min_clearance` clear on the legs
    the open hand moves along (the close and the lift squeeze towards targets past the object, which stops the
    fingers first). The guards check every command, so a path through the table or out of the box is no plan."""
    for name, a, b in plan.legs():
        samples = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        for s in np.linspace(0.0, 1.0, samples + 1)[1:]:
            q = a + s * (b - a)
            why = check(dict(zip(joint_names, map(float, q))))
            if not why and clearance is not None and name not in ("closed", "lift") and (gap := clearance(q)) < min_clearance:
                why = f"{gap * 1e3:.1f} mm clearance"
            if why:
                return f"to the {name} ({s:.0%} of the way): {why}"
    return ""


def via_raised_pregrasp(plan: GraspPlan, joint_names, check, clearance=None) -> GraspPlan | None:
    """The plan approaching from above its pre-grasp (via the raised pre-grasp, then straight down to it) when
    that path is clear; None when it already does, or that path is blocked."""
    if plan.approach_via is not None:
        return None
    via = replace(plan, approach_via=plan.retreat)
    return None if blocked_leg(via, joint_names, check, clearance) else via


def departure(ik: WholeBodyIK, start: np.ndarray, config: GraspPlanConfig) -> np.ndarray | None:
    """`start` with the palm raised straight up by the depart height, the hand as it is; None when the IK finds
    no such configuration."""
    hand_idx = [ik.joint_names.index(n) for n in ik.hand_joints]
    palm = ik.forward(start, [ik.assembly.palm_link])[ik.assembly.palm_link].copy()
    palm[2, 3] += config.depart_height
    solve = ik.solve(hand_target(ik, palm, start[hand_idx]), start)
    if not solve.converged:
        return None
    depart = solve.joints.copy()
    depart[hand_idx] = start[hand_idx]
    return depart


def via_departure(plan: GraspPlan, depart: np.ndarray, joint_names, check, clearance=None) -> GraspPlan | None:
    """The plan leaving its start by `depart` (`departure` of its start), then via the raised pre-grasp down to
    the pre-grasp: for a hand that starts so near the object that any way on from the start brushes it. None
    when the plan already departs or that path is blocked."""
    if plan.depart is not None:
        return None
    departing = replace(plan, depart=depart, approach_via=plan.retreat)
    return None if blocked_leg(departing, joint_names, check, clearance) else departing


def with_clear_path(plan: GraspPlan, joint_names, check, clearance=None) -> tuple[GraspPlan, str]:
    """The plan itself when its path is clear; else the approach via the raised pre-grasp when that one is;
    else the plan and why its path is not (the first blocked leg)."""
    why = blocked_leg(plan, joint_names, check, clearance)
    if not why:
        return plan, ""
    via = via_raised_pregrasp(plan, joint_names, check, clearance)
    return (via, "") if via is not None else (plan, why)


def finger_of_joints(ik: WholeBodyIK) -> np.ndarray:
    """Per joint (whole-body order): the index of the finger (fingertip link) a flexing hand joint moves, -1 for
    every other joint. Blocked joints on two fingers are a grasp; on one finger, a finger on an edge."""
    hand_idx = np.array([ik.joint_names.index(n) for n in ik.hand_joints])
    flexing = flexing_joints(ik.lower[hand_idx], ik.upper[hand_idx], ik.home[hand_idx])
    tips = list(ik.assembly.hand.config.fingertip_links)
    finger = np.full(len(ik.joint_names), -1)
    for i, name, flexes in zip(hand_idx, ik.hand_joints, flexing):
        moved = set(ik.assembly.moved_links(name))
        on = [k for k, tip in enumerate(tips) if tip in moved]
        if flexes and len(on) == 1:
            finger[i] = on[0]
    return finger


class Phase(str, Enum):
    IDLE = "idle"
    APPROACH = "approach"
    GRASP = "grasp"
    CLOSE = "close"
    LIFT = "lift"
    HOLD = "hold"
    DONE = "done"
    RETREAT = "retreat"
    RETURN = "return"
    FAILED = "failed"
    ABORTED = "aborted"


TERMINAL = (Phase.DONE, Phase.FAILED, Phase.ABORTED)
FOLLOWED_PHASES = (Phase.APPROACH, Phase.GRASP, Phase.CLOSE, Phase.LIFT)
"""The phases that follow a moving object (`GraspExecutor.retarget`)."""


@dataclass(frozen=True)
class Outcome:
    """How an attempt ended: `verdict` lifted (held through the hold), no_contact, slipped, timeout or fault,
    and `reason`, the executor's own words for it."""

    verdict: str
    reason: str


@dataclass(frozen=True)
class Transition:
    time_s: float
    source: Phase
    target: Phase
    reason: str


class GraspExecutor:
    """One grasp. Call `update` once per control cycle with the measured state; it
    returns the joint targets to send."""

    def __init__(self, plan: GraspPlan, trajectory: OnlineTrajectory, arm_joints: int, fingers: np.ndarray,
                 config: ExecutionConfig = ExecutionConfig(), finger_names: tuple[str, ...] = (),
                 thumb: str = "", following: bool = False):
        """Joints in whole-body order, the arm's first; fingers: `finger_of_joints` (which joints tell contact),
        finger_names: their fingertip links, for the reasons it gives; thumb: the opposing finger's fingertip
        link, which must be among the blocked ones before the lift (none given: any fingers will do);
        following: the object moves and the plan is re-targeted every cycle (`retarget`)."""
        self.plan, self.trajectory, self.config, self.following = plan, trajectory, config, following
        self.arm, self.hand = slice(0, arm_joints), slice(arm_joints, None)
        self.fingers = np.asarray(fingers)
        self.finger_names = finger_names
        self.thumb = finger_names.index(thumb) if thumb else None
        self.phase = Phase.IDLE
        self.transitions: list[Transition] = []
        self.failure = ""
        """Why the attempt failed, one of: timeout, no_contact, slipped, fault, out_of_reach (`give_up`); empty
        while it has not."""
        self.failure_reason = ""
        """The executor's words for that failure (empty while there is none)."""
        self.lifted_with: tuple[str, ...] = ()
        """The fingertip links of the fingers blocked when the lift began (empty until it does)."""
        self.held_with: tuple[str, ...] = ()
        """Those still blocked at the end of the hold (empty unless done)."""
        self._entered = 0.0
        self._closing = self.plan.closed.copy()
        self._steps = 0
        self._slipping_since: float | None = None
        self._object_start: float | None = None
        self._reported = 0
        self._waypoints: list[str] = []
        """The plan's approach waypoints (GraspPlan.approach_waypoints) still to reach, the one headed for first."""
        self._within_since: float | None = None
        """Following: since when the arm has been within arm_tolerance of its moving target."""
        self._blocked_reach = False

    @property
    def entered(self) -> float:
        """When the current phase began (the executor's clock)."""
        return self._entered

    @property
    def outcome(self) -> Outcome | None:
        """How the attempt ended; None while it runs (returning to the start after a failure included)."""
        if self.phase not in TERMINAL:
            return None
        last = self.transitions[-1].reason
        if self.phase == Phase.DONE:
            return Outcome("lifted", last)
        if self.phase == Phase.ABORTED:
            return Outcome("fault", last)
        return Outcome(self.failure, self.failure_reason or last)

    def new_transitions(self) -> list[Transition]:
        """The transitions made since the last call (for a caller that reports each once)."""
        fresh = self.transitions[self._reported:]
        self._reported = len(self.transitions)
        return fresh

    def _go(self, now: float, phase: Phase, reason: str, target: np.ndarray | None = None, speed: float = 1.0) -> None:
        self.transitions.append(Transition(now, self.phase, phase, reason))
        self.phase, self._entered, self._within_since = phase, now, None
        if target is not None:
            self.trajectory.set_target(target, speed)
        elif phase in (Phase.ABORTED,):
            self.trajectory.stop()
        else:  # the hold: where the lift went, no longer moving with a followed object
            self.trajectory.come_to_rest()

    def give_up(self, now: float, cause: str, reason: str) -> None:
        """End a running attempt from outside (the object moved out of reach): as a failure of `cause` with the
        fingers on or near the object, backed off to the retreat."""
        if self.phase not in TERMINAL and self.phase not in (Phase.IDLE, Phase.RETREAT, Phase.RETURN):
            self._fail(now, cause, reason)

    def _fail(self, now: float, cause: str, reason: str) -> None:
        """A failure with the fingers on or near the object: open the hand away from it, then go back. In the
        approach the hand is not yet at the object: straight back to the start, the way it came (the retreat of
        a plan followed for long, about a turning object, can lie where no checked path leads)."""
        self.failure, self.failure_reason = cause, reason
        if self.phase == Phase.APPROACH:
            self._go(now, Phase.RETURN, reason, self.plan.start)
        else:
            self._go(now, Phase.RETREAT, reason, self.plan.retreat)

    def _waypoint(self, name: str) -> np.ndarray:
        return dict(self.plan.approach_waypoints())[name]

    def start(self, now: float, object_height: float | None = None) -> None:
        self._object_start = object_height
        self._waypoints = [name for name, _ in self.plan.approach_waypoints()]
        first = self._waypoints[0]
        why = {"depart": "start: up from the object first (the hand starts near it)",
               "via": "start: above the pre-grasp (the straight path is blocked or brushes the object)",
               "pregrasp": "start: to the pre-grasp"}[first]
        self._go(now, Phase.APPROACH, why, self._waypoint(first))

    def retarget(self, plan: GraspPlan, rates: dict[str, np.ndarray] | None = None) -> None:
        """The plan moved with the object (planner.motion.moving_target.FollowedPlan): the trajectory heads for
        the moved configuration of the phase it is in - the approach, the reach, the close and the lift (the
        object's foot rides the conveyor until the lift has raised it off; a hand that stopped there would tip it
        out of the fingers); in the hold the object is in the hand. `rates`: per configuration of the plan, its
        joint velocity while it moves with the object, for the trajectory to arrive moving with it."""
        self.plan = plan
        speed = 1.0
        if self.phase == Phase.APPROACH:
            if self._waypoints[0] == "depart":  # rising from the start: not with the object
                return
            name = "approach_via" if self._waypoints[0] == "via" else "pregrasp"
            target = getattr(plan, name)
        elif self.phase == Phase.GRASP:
            name, target = "reach", plan.reach
        elif self.phase == Phase.CLOSE and not self._blocked_reach:
            self._closing[self.arm] = plan.closed[self.arm]
            name, target = "closed", self._closing
        elif self.phase == Phase.LIFT:
            name, target, speed = "lift", self._lift_target(), self.config.lift_speed
        else:
            return
        # the approach and the reach keep their straight lines; the fingers' close and the lift need not
        self.trajectory.set_target(target, speed, None if rates is None else rates.get(name),
                                   synchronised=self.phase in (Phase.APPROACH, Phase.GRASP))

    def switch(self, plan: GraspPlan) -> None:
        """During the approach, a newer grasp's plan replaces the executed one (bounded: near it, so that the
        trajectory is re-targeted rather than restarted); the approach heads for its pre-grasp, or its via if
        it has one and the arm has not yet passed the old one's. A failed attempt still returns to the start."""
        if self.phase != Phase.APPROACH:
            raise RuntimeError(f"a grasp is switched only during the approach, not in {self.phase.value}")
        self.plan = replace(plan, start=self.plan.start, depart=self.plan.depart)
        self._closing = self.plan.closed.copy()
        self._waypoints = [name for name, _ in self.plan.approach_waypoints() if name in self._waypoints]
        self.trajectory.set_target(self._waypoint(self._waypoints[0]))

    def _arrived(self, measured: np.ndarray, now: float) -> bool:
        s = self.trajectory.state
        close = float(np.abs(measured[self.arm] - self.trajectory.target[self.arm]).max()) < self.config.arm_tolerance
        if not (self.following and self.phase in FOLLOWED_PHASES):
            return s.finished and close
        # a moving target: the trajectory never finishes; arrived once the arm has kept up for a while
        self._within_since = (now if self._within_since is None else self._within_since) if close else None
        return close and now - self._within_since >= self.config.follow_settle_seconds

    def blocked_fingers(self, measured: np.ndarray) -> set[int]:
        """Fingers with a flexing joint held short of its commanded position by more than blocked_error."""
        short = self.trajectory.state.position - measured
        return {int(f) for f, d in zip(self.fingers, short) if f >= 0 and d > self.config.blocked_error}

    def _names(self, fingers: set[int]) -> tuple[str, ...]:
        return tuple(self.finger_names[f] if f < len(self.finger_names) else str(f) for f in sorted(fingers))

    def _named(self, fingers: set[int]) -> str:
        names = self._names(fingers)
        return f"{len(fingers)} finger(s) blocked" + (f" ({', '.join(names)})" if names else "")

    def _rise(self, object_height: float | None) -> str:
        if object_height is None or self._object_start is None:
            return ""
        return f"; tracked object {100 * (object_height - self._object_start):+.1f} cm"

    def update(self, now: float, measured: np.ndarray, object_height: float | None = None,
               fault: str = "") -> np.ndarray:
        c = self.config
        if fault and self.phase not in TERMINAL:
            self.failure = "fault"
            self._go(now, Phase.ABORTED, f"fault: {fault}")
        state = self.trajectory.step()
        if self.phase in TERMINAL or self.phase == Phase.IDLE:
            return state.position
        elapsed = now - self._entered
        if elapsed > c.phase_timeout:
            if self.phase in (Phase.RETREAT, Phase.RETURN):
                self._go(now, Phase.FAILED, f"{self.phase.value} timed out after {elapsed:.1f} s ({self.failure})")
            else:
                self._fail(now, "timeout", f"{self.phase.value} timed out after {elapsed:.1f} s")
            return state.position
        if self.phase == Phase.APPROACH and self._arrived(measured, now):
            reached = self._waypoints.pop(0)
            if self._waypoints:
                why = {"depart": "up from the object: on", "via": "above the pre-grasp: down to it"}[reached]
                self._go(now, Phase.APPROACH, why, self._waypoint(self._waypoints[0]))
            else:
                self._go(now, Phase.GRASP, "at the pre-grasp", self.plan.reach)
        elif self.phase == Phase.GRASP and self._arrived(measured, now):
            self._closing[self.arm] = self.plan.closed[self.arm]
            self._go(now, Phase.CLOSE, "at the grasp pose: closing", self._closing)
        elif self.phase == Phase.GRASP and (state.finished or self.following) and elapsed > c.blocked_reach_seconds:
            short = float(np.abs(measured[self.arm] - self.trajectory.target[self.arm]).max())
            self._closing[self.arm] = measured[self.arm]
            self._blocked_reach = True
            self._go(now, Phase.CLOSE, f"palm blocked {short:.3f} rad short of the grasp pose: closing there",
                     self._closing)
        elif self.phase == Phase.CLOSE and self._hand_settled(state) and elapsed >= c.settle_seconds:
            self._close_step(now, measured)
        elif self.phase in (Phase.LIFT, Phase.HOLD):
            blocked = self.blocked_fingers(measured)
            if len(blocked) < c.hold_fingers:
                self._slipping_since = now if self._slipping_since is None else self._slipping_since
                if now - self._slipping_since >= c.slip_seconds:
                    self._fail(now, "slipped", f"object slipped during the {self.phase.value}: {self._named(blocked)} "
                               f"after {now - self._entered:.1f} s{self._rise(object_height)}")
                    return self.trajectory.state.position
            else:
                self._slipping_since = None
            if self.phase == Phase.LIFT and self._arrived(measured, now):
                self._go(now, Phase.HOLD, f"lifted {100 * self.plan.lift_height:.0f} cm: holding")
            elif self.phase == Phase.HOLD and elapsed >= c.hold_seconds:
                self.held_with = self._names(blocked)
                self._go(now, Phase.DONE, f"held {elapsed:.1f} s, {self._named(blocked)}{self._rise(object_height)}")
        elif self.phase == Phase.RETREAT and self._arrived(measured, now):
            self._go(now, Phase.RETURN, "clear of the object: back to the start", self.plan.start)
        elif self.phase == Phase.RETURN and self._arrived(measured, now):
            self._go(now, Phase.FAILED, f"back at the start ({self.failure})")
        return self.trajectory.state.position

    def _hand_settled(self, state) -> bool:
        """The trajectory has brought the hand to its closing target (the whole trajectory has, unless the arm
        follows a moving object)."""
        if not self.following:
            return state.finished
        return float(np.abs(state.position[self.hand] - self.trajectory.target[self.hand]).max()) < 1e-3

    def _close_step(self, now: float, measured: np.ndarray) -> None:
        """Contact-seeking close: fingers that nothing blocks close further, a step at a time, until enough
        fingers are blocked (then lift) or the steps or the joint ranges run out (then no grasp)."""
        c = self.config
        blocked = self.blocked_fingers(measured)
        if len(blocked) >= c.min_fingers and (self.thumb is None or self.thumb in blocked):
            self.lifted_with = self._names(blocked)
            self._go(now, Phase.LIFT, f"closed: {self._named(blocked)} after {self._steps} extra step(s): lifting",
                     self._lift_target(), c.lift_speed)
            return
        free = np.array([f >= 0 and int(f) not in blocked for f in self.fingers])
        upper = self.trajectory.limits.upper
        room = free & (self._closing < upper - 1e-6)
        if self._steps >= c.max_close_steps or not room.any():
            if len(blocked) >= c.min_fingers:  # no thumb, but fingers on it: letting go would knock it over
                self.lifted_with = self._names(blocked)
                self._go(now, Phase.LIFT, f"closed without the thumb: {self._named(blocked)} after {self._steps} "
                                          "extra step(s): lifting", self._lift_target(), c.lift_speed)
                return
            self._fail(now, "no_contact", f"the close found {self._named(blocked)} of {c.min_fingers} needed "
                                          f"after {self._steps} extra step(s)")
            return
        self._steps += 1
        self._closing = np.where(room, np.minimum(self._closing + c.close_step, upper), self._closing)
        self._go(now, Phase.CLOSE, f"{self._named(blocked)}: closing the others {c.close_step} rad "
                                   f"further (step {self._steps})", self._closing)

    def _lift_target(self) -> np.ndarray:
        """The lift with the hand as the close left it (the extra steps included)."""
        lift = self.plan.lift.copy()
        lift[self.hand] = self._closing[self.hand]
        return lift
