"""Keeping a grasp plan on a moving object: the object's motion fitted to its tracked poses, and the plan's
configurations moved with it by differential IK, cheap enough to re-target the trajectory every control
cycle, with the joint velocities that move with the object as the trajectory's target velocity.

The model is an object moving on the table (a conveyor, T(R,O) Sec. IV-E's constant-velocity case; a tray
nudging it, the random-perturbation case): it slides and turns about the vertical, and the grasp, planned on
the object where it was seen, keeps its place and orientation relative to the object, so each
configuration's palm is moved by the object's planar motion. Its state is a planar pose (x, y, z, yaw): the
tracked position and the turn about the vertical since the follower first saw it. Between the camera's
frames (and once the hand hides the object) the state is extrapolated at the fitted rates.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from planner.motion.config import FollowConfig
from planner.motion.grasp_execution import FOLLOWED_PHASES, GraspExecutor, GraspPlan, Phase
from planner.motion.whole_body_ik import WholeBodyIK

FOLLOWED = ("approach_via", "pregrasp", "reach", "closed", "lift", "retreat")
"""The plan's configurations that move with the object (the start, where a failed attempt returns, does not)."""
AHEAD = {Phase.APPROACH: ("pregrasp", "reach", "lift", "retreat"), Phase.GRASP: ("reach", "lift", "retreat"),
         Phase.CLOSE: ("closed", "lift", "retreat"), Phase.LIFT: ("lift", "retreat")}
"""Per followed phase, the configurations the attempt may still go to (a failure backs off to the retreat)."""


class ObjectMotion:
    """The tracked object's state (a vector: the follower's planar pose) and its rate: a least-squares line
    through its states of the last `window_s` seconds (capture times on the graph's clock), fitted once per
    state seen."""

    def __init__(self, config: FollowConfig = FollowConfig()):
        self.config = config
        self._seen: deque[tuple[int, np.ndarray]] = deque()
        self._line: tuple[int, np.ndarray, np.ndarray] | None = None
        """(newest capture time, the line's state then, rate), None until min_poses are in the window."""
        self._frozen = False

    def add(self, stamp_ns: int, state: np.ndarray) -> None:
        if self._frozen or (self._seen and stamp_ns <= self._seen[-1][0]):
            return
        self._seen.append((stamp_ns, np.asarray(state, dtype=float).copy()))
        while self._seen and (stamp_ns - self._seen[0][0]) > self.config.window_s * 1e9:
            self._seen.popleft()
        if len(self._seen) < max(2, self.config.min_poses):
            self._line = None
            return
        t = np.array([s for s, _ in self._seen], dtype=float) / 1e9
        x = np.stack([p for _, p in self._seen])
        centred = t - t.mean()
        velocity = (centred[:, None] * (x - x.mean(0))).sum(0) / (centred**2).sum()
        # the line's state at the newest capture time: less noisy than the newest state itself
        self._line = (self._seen[-1][0], x.mean(0) + velocity * centred[-1], velocity)

    def velocity(self) -> np.ndarray | None:
        """The state's rate (m/s in the base frame, rad/s); None until min_poses states are in the window."""
        return None if self._line is None else self._line[2]

    def predict(self, now_ns: int) -> np.ndarray | None:
        """The object's state at `now_ns`, extrapolated from the line's newest state at its rate."""
        if self._line is None:
            return None
        stamp, position, velocity = self._line
        return position + velocity * (now_ns - stamp) / 1e9

    def freeze(self) -> None:
        """Extrapolate from here on, ignoring what the tracker reports (the hand hides the object as it closes:
        the tracked pose then follows the fingers)."""
        self._frozen = self._line is not None


def planar_motion(origin: np.ndarray, state: np.ndarray) -> np.ndarray:
    """4x4: the rigid motion that takes an object at planar pose `origin` (x, y, z, yaw) to `state`: a turn
    about the vertical through its position, and the shift between the positions."""
    turn = state[3] - origin[3]
    out = np.eye(4)
    out[:2, :2] = [[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]
    out[:3, 3] = state[:3] - out[:3, :3] @ origin[:3]
    return out


class FollowedPlan:
    """A grasp plan moved with an object on the table: each followed configuration's arm joints shifted by the
    damped pseudo-inverse of its palm Jacobian applied to the palm's twist under the object's planar motion (a
    shift, and a turn about the vertical through the object's position), linearised anew each `relinearise`
    metres or `relinearise_turn` radians of it, the hand joints as planned. At each linearisation the palm's
    true pose is checked against where the plan wants it: near the edge of the arm's reach the damped steps
    stop moving the palm there (`strayed`)."""

    def __init__(self, ik: WholeBodyIK, plan: GraspPlan, anchor: np.ndarray, config: FollowConfig = FollowConfig()):
        """anchor: the object's planar pose (x, y, z, yaw; base frame) the plan was made for."""
        self.ik, self.config = ik, config
        self.arm = np.array([ik.joint_names.index(n) for n in ik.arm_joints])
        self.limited = ""
        self.strayed: dict[str, float] = {}
        """Followed configurations whose palm is off where the plan wants it by more than `follow_tolerance`
        (m, position; a rotation counts 1 cm a 0.1 rad), at the last linearisation."""
        self._anchor = np.asarray(anchor, dtype=float).copy()
        if self._anchor.shape != (4,):
            raise ValueError(f"a followed plan's anchor is a planar pose (x, y, z, yaw), got {self._anchor.shape}")
        palm = ik.assembly.palm_link
        self._wanted = {name: ik.forward(getattr(plan, name), [palm])[palm] for name in FOLLOWED
                        if getattr(plan, name) is not None}
        self._linearised(plan, self._anchor)

    def _linearised(self, plan: GraspPlan, state: np.ndarray, newton_steps: int = 3) -> None:
        """Linearise at `plan` for the object at `state`, each configuration first brought back (Newton steps)
        onto the palm pose the plan wants there: the linear steps' small errors do not pile up, and what is left
        after them is the arm not reaching (`strayed`)."""
        from scipy.spatial.transform import Rotation

        moved, self._gains, self._levers, self.strayed = {}, {}, {}, {}
        motion = planar_motion(self._anchor, state)
        for name, wanted in self._wanted.items():
            target = motion @ wanted
            q = getattr(plan, name).copy()
            for step in range(newton_steps):
                gain, here = self._inverse_jacobian(q)
                error = np.concatenate([target[:3, 3] - here[:3, 3],
                                        Rotation.from_matrix(target[:3, :3] @ here[:3, :3].T).as_rotvec()])
                off = float(np.linalg.norm(error[:3]) + 0.1 * np.linalg.norm(error[3:]))
                if off < 1e-4 or step == newton_steps - 1:
                    break
                q[self.arm] = np.clip(q[self.arm] + gain @ error, self.ik.lower[self.arm], self.ik.upper[self.arm])
            if off > self.config.follow_tolerance:
                self.strayed[name] = off
            moved[name], self._gains[name] = q, gain
            self._levers[name] = target[:3, 3] - state[:3]  # the palm from the object's vertical axis
        self._base, self._state = replace(plan, **moved), state.copy()

    def _inverse_jacobian(self, q: np.ndarray, eps: float = 1e-5, damping: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """(arm joints, 6) damped least-squares inverse of the palm's (linear, angular) Jacobian at q, and the
        palm's pose there."""
        from scipy.spatial.transform import Rotation

        palm = self.ik.assembly.palm_link
        here = self.ik.forward(q, [palm])[palm]
        columns = []
        for i in self.arm:
            moved = q.copy()
            moved[i] += eps
            there = self.ik.forward(moved, [palm])[palm]
            turn = Rotation.from_matrix(there[:3, :3] @ here[:3, :3].T).as_rotvec()
            columns.append(np.concatenate([there[:3, 3] - here[:3, 3], turn]) / eps)
        jacobian = np.stack(columns, axis=1)
        return jacobian.T @ np.linalg.inv(jacobian @ jacobian.T + damping * np.eye(6)), here

    def _twist(self, name: str, change: np.ndarray) -> np.ndarray:
        """The palm's (linear, angular) motion of configuration `name` for a small change of the object's planar
        pose (or its rate): the shift, plus the turn about the vertical through the object's position."""
        spin = np.array([0.0, 0.0, change[3]])
        return np.concatenate([change[:3] + np.cross(spin, self._levers[name]), spin])

    def _shifted(self, base: GraspPlan, change: np.ndarray) -> GraspPlan:
        moved = {}
        self.limited = ""
        for name, gain in self._gains.items():
            q = getattr(base, name).copy()
            wanted = q[self.arm] + gain @ self._twist(name, change)
            q[self.arm] = np.clip(wanted, self.ik.lower[self.arm], self.ik.upper[self.arm])
            if not self.limited and not np.allclose(q[self.arm], wanted, rtol=0.0, atol=1e-9):
                self.limited = name
            moved[name] = q
        return replace(base, **moved)

    def rates(self, velocity: np.ndarray) -> dict[str, np.ndarray]:
        """Per followed configuration, its joint velocity (all joints) while the object's planar pose changes at
        `velocity` (m/s, rad/s)."""
        out = {}
        for name, gain in self._gains.items():
            rate = np.zeros(len(self.ik.joint_names))
            rate[self.arm] = gain @ self._twist(name, np.asarray(velocity, dtype=float))
            out[name] = rate
        return out

    def ahead(self, state: np.ndarray) -> GraspPlan:
        """The plan for the object at planar pose `state` by the current linearisation alone (a look ahead,
        which leaves the linearisation where `at` put it)."""
        return self._shifted(self._base, np.asarray(state, dtype=float) - self._state)

    def at(self, state: np.ndarray) -> GraspPlan:
        """The plan for the object at planar pose `state` (base frame); `limited` then names the first
        configuration whose arm joints hit a limit on the way there ("" if none did)."""
        change = np.asarray(state, dtype=float) - self._state
        steps = math.ceil(max(np.linalg.norm(change[:3]) / self.config.relinearise,
                              abs(change[3]) / self.config.relinearise_turn))
        for _ in range(steps - 1):  # small steps: the model is linear
            self._linearised(self._shifted(self._base, change / steps), self._state + change / steps)
        return self._shifted(self._base, np.asarray(state, dtype=float) - self._state)


def switch_candidates(palm: np.ndarray, palms: np.ndarray, config: FollowConfig) -> list[int]:
    """Indices of the candidate palm poses `palms` (K, 4, 4) within the switch bounds of the executed grasp's
    `palm` (4x4; all in the object's frame), nearest first (`switch_turn` weighs as much as `switch_shift`)."""
    palms = np.asarray(palms, dtype=float)
    shift = np.linalg.norm(palms[:, :3, 3] - palm[:3, 3], axis=1)
    cosine = (np.einsum("kij,ij->k", palms[:, :3, :3], palm[:3, :3]) - 1) / 2
    turn = np.arccos(np.clip(cosine, -1.0, 1.0))
    near = np.flatnonzero((shift <= config.switch_shift) & (turn <= config.switch_turn))
    return [int(k) for k in near[np.argsort(shift[near] / config.switch_shift + turn[near] / config.switch_turn,
                                            kind="stable")]]


def switch_step(ik: WholeBodyIK, current: GraspPlan, candidate: GraspPlan, limit: float) -> str:
    """Why switching the executed plan `current` to `candidate` is no bounded switch ("" if it is): an arm joint
    of the pre-grasp, the reach or the closed configuration moves more than `limit` rad."""
    arm = np.array([ik.joint_names.index(n) for n in ik.arm_joints])
    for name in ("pregrasp", "reach", "closed"):
        step = np.abs(getattr(candidate, name)[arm] - getattr(current, name)[arm])
        if step.max() > limit:
            return f"its {name} moves {ik.arm_joints[int(step.argmax())]} by {step.max():.2f} rad (> {limit:.2f})"
    return ""


class ObjectFollower:
    """Keeps an executing grasp on a moving object: the object's motion from its tracked poses, and once an
    attempt starts, its plan moved to the object's predicted planar pose every control cycle through the
    followed phases. From the reach on the motion is frozen: the closing hand hides the object, and once lifted
    the tracked object is the hand's own motion (followed, it would lift itself without end)."""

    def __init__(self, ik: WholeBodyIK, config: FollowConfig = FollowConfig()):
        self.ik, self.config = ik, config
        self.motion = ObjectMotion(config)
        self.plan: FollowedPlan | None = None
        self._path_checked, self._resting = -math.inf, False
        self._reference: np.ndarray | None = None
        """The rotation of the first pose seen since the last reset: yaw counts from it."""
        self._yaw = 0.0

    def planar(self, pose: np.ndarray) -> np.ndarray:
        """(x, y, z, yaw) of a tracked object pose (4x4, base frame): yaw the turn about the vertical since the
        first pose seen (unwrapped, so that it never jumps by a turn; 0 throughout with `follow_turn` off)."""
        pose = np.asarray(pose, dtype=float)
        if self._reference is None:
            self._reference = pose[:3, :3].copy()
        if self.config.follow_turn:
            turned = pose[:3, :3] @ self._reference.T
            yaw = math.atan2(turned[1, 0] - turned[0, 1], turned[0, 0] + turned[1, 1])
            self._yaw = yaw + 2 * math.pi * round((self._yaw - yaw) / (2 * math.pi))
        return np.array([*pose[:3, 3], self._yaw])

    def seen(self, stamp_ns: int, pose: np.ndarray) -> None:
        """A tracked object pose (4x4, base frame) captured at `stamp_ns`."""
        self.motion.add(stamp_ns, self.planar(pose))

    def ready(self) -> bool:
        """Whether the object's motion is known (a plan may start)."""
        return self.motion.velocity() is not None

    def followable(self, plan: GraspPlan, anchor: np.ndarray) -> str:
        """Why `plan`, made for the object at pose `anchor` (4x4), could not follow it for `plan_horizon_s` at its
        rates ("" if it could): a grasp at the edge of the arm's reach, where the object is going, is no grasp
        to start on a moving object."""
        velocity, horizon = self.motion.velocity(), self.config.plan_horizon_s
        if velocity is None or not (np.linalg.norm(velocity[:3]) * horizon > self.config.relinearise
                                    or abs(velocity[3]) * horizon > self.config.relinearise_turn):
            return ""
        state = self.planar(anchor)
        trial = FollowedPlan(self.ik, plan, state, self.config)
        trial.at(state + velocity * horizon)
        reason = (f"the {trial.limited} at a joint limit" if trial.limited else
                  ", ".join(f"the {name}'s palm {1e3 * off:.0f} mm off" for name, off in trial.strayed.items()))
        if not reason:
            return ""
        travel, turn = 100 * np.linalg.norm(velocity[:3]) * horizon, np.degrees(abs(velocity[3])) * horizon
        turned = f", {turn:.0f} deg" if turn >= 1 else ""
        return f"cannot follow the object for {horizon:.0f} s ({travel:.0f} cm{turned}): {reason}"

    def start(self, plan: GraspPlan, anchor: np.ndarray) -> None:
        """An attempt on `plan`, made for the object at pose `anchor` (4x4, base frame)."""
        self.plan = FollowedPlan(self.ik, plan, self.planar(anchor), self.config)
        self._path_checked, self._resting = -math.inf, False

    def reset(self) -> None:
        """After a failed attempt: the object's motion as seen from now on."""
        self.motion, self.plan = ObjectMotion(self.config), None
        self._path_checked, self._resting = -math.inf, False
        self._reference, self._yaw = None, 0.0

    def _path_outside(self, executor: GraspExecutor, check, now: float) -> str:
        """Why the trajectory's path to its current target would leave the drivers' workspace, or "" (also when
        the last check was less than `path_check_period_s` ago)."""
        if now - self._path_checked < self.config.path_check_period_s:
            return ""
        self._path_checked = now
        for q in executor.trajectory.path_ahead(self.config.path_step_s):
            if outside := check(dict(zip(self.ik.joint_names, map(float, q)))):
                return f"the trajectory to the {executor.phase.value} target would put the {outside}"
        return ""

    def update(self, executor: GraspExecutor, now_ns: int, now: float, check=None) -> None:
        """Once per control cycle, before the executor's update (`now`: the executor's clock). `check`: the
        drivers' workspace check (joint name -> position -> "" or why; core.safety.palm_workspace_check). An
        object carried where the arm cannot follow - a joint at its limit, or a palm the drivers would refuse,
        on a configuration still ahead, now or where the object will be `lookahead_s` from now (the trajectory
        needs the time to turn away), or on the trajectory's path to its target - ends the attempt
        (`out_of_reach`, the hand backed off from the last plan that could be followed, or in the approach sent
        back to the start) instead of a refused
        command."""
        if self.plan is None or executor.phase not in FOLLOWED_PHASES:
            return
        if executor.phase == Phase.LIFT and now - executor.entered > self.config.lift_follow_s:
            if not self._resting:  # a new path, braking, is checked at once
                self._resting, self._path_checked = True, -math.inf
            executor.trajectory.come_to_rest()  # off the conveyor: the rest of the lift goes straight up
            if check is not None and (why := self._path_outside(executor, check, now)):
                executor.give_up(now, "out_of_reach", f"the object moved out of reach: {why}")
            return
        if executor.phase != Phase.APPROACH:
            self.motion.freeze()
        where = self.motion.predict(now_ns)
        if where is None:
            return
        moved = self.plan.at(where)
        ahead = AHEAD[executor.phase]
        why = f"the {self.plan.limited} has a joint at its limit" if self.plan.limited in ahead else ""
        strayed = next((name for name in ahead if name in self.plan.strayed), None)
        if strayed and not why:
            why = (f"the arm cannot follow it there (the {strayed}'s palm {1e3 * self.plan.strayed[strayed]:.0f} mm "
                   "off the plan's)")
        if check is not None and not why:
            later = self.plan.ahead(where + self.motion.velocity() * self.config.lookahead_s)
            why = next((f"the {name} would put the {outside}{soon}"
                        for plan, soon in ((moved, ""), (later, f" in {self.config.lookahead_s:.1f} s"))
                        for name in ahead
                        if (outside := check(dict(zip(self.ik.joint_names, map(float, getattr(plan, name))))))), "")
            why = why or self._path_outside(executor, check, now)
        if why:
            executor.give_up(now, "out_of_reach", f"the object moved out of reach: {why}")
        else:
            executor.retarget(moved, self.plan.rates(self.motion.velocity()))

