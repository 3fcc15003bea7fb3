"""Keeping a grasp plan on a moving object: the object's velocity fitted to its tracked positions, and the
plan's configurations moved with it by differential IK, cheap enough to re-target the trajectory every
control cycle, with the joint velocities that move with the object as the trajectory's target velocity.

The model is a translating object (a conveyor, T(R,O) Sec. IV-E's constant-velocity case): the grasp, planned
on the object where it was seen, keeps its place and orientation relative to the object while the object
slides on the table, so each configuration's palm is translated by the object's displacement and keeps its
orientation. Between the camera's frames (and once the hand hides the object) the position is extrapolated
at the fitted velocity.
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
    """The tracked object's position and velocity: a least-squares line through its positions of the last
    `window_s` seconds (capture times on the graph's clock), fitted once per position seen."""

    def __init__(self, config: FollowConfig = FollowConfig()):
        self.config = config
        self._seen: deque[tuple[int, np.ndarray]] = deque()
        self._line: tuple[int, np.ndarray, np.ndarray] | None = None
        """(newest capture time, the line's position then, velocity), None until min_poses are in the window."""
        self._frozen = False

    def add(self, stamp_ns: int, position: np.ndarray) -> None:
        if self._frozen or (self._seen and stamp_ns <= self._seen[-1][0]):
            return
        self._seen.append((stamp_ns, np.asarray(position, dtype=float).copy()))
        while self._seen and (stamp_ns - self._seen[0][0]) > self.config.window_s * 1e9:
            self._seen.popleft()
        if len(self._seen) < max(2, self.config.min_poses):
            self._line = None
            return
        t = np.array([s for s, _ in self._seen], dtype=float) / 1e9
        x = np.stack([p for _, p in self._seen])
        centred = t - t.mean()
        velocity = (centred[:, None] * (x - x.mean(0))).sum(0) / (centred**2).sum()
        # the line's position at the newest capture time: less noisy than the newest position itself
        self._line = (self._seen[-1][0], x.mean(0) + velocity * centred[-1], velocity)

    def velocity(self) -> np.ndarray | None:
        """m/s in the base frame; None until min_poses positions are in the window."""
        return None if self._line is None else self._line[2]

    def predict(self, now_ns: int) -> np.ndarray | None:
        """The object's position at `now_ns`, extrapolated from the line's newest position at the velocity."""
        if self._line is None:
            return None
        stamp, position, velocity = self._line
        return position + velocity * (now_ns - stamp) / 1e9

    def freeze(self) -> None:
        """Extrapolate from here on, ignoring what the tracker reports (the hand hides the object as it closes:
        the tracked pose then follows the fingers)."""
        self._frozen = self._line is not None


class FollowedPlan:
    """A grasp plan moved with a translating object: each followed configuration's arm joints shifted by the
    damped pseudo-inverse of its palm Jacobian applied to (displacement, no rotation), linearised anew each
    `relinearise` metres of travel, the hand joints as planned. At each linearisation the palm's true pose is
    checked against where the plan wants it: near the edge of the arm's reach the damped steps stop moving the
    palm there (`strayed`)."""

    def __init__(self, ik: WholeBodyIK, plan: GraspPlan, anchor: np.ndarray, config: FollowConfig = FollowConfig()):
        """anchor: the object's position (base frame) the plan was made for."""
        self.ik, self.config = ik, config
        self.arm = np.array([ik.joint_names.index(n) for n in ik.arm_joints])
        self.limited = ""
        self.strayed: dict[str, float] = {}
        """Followed configurations whose palm is off where the plan wants it by more than `follow_tolerance`
        (m, position; a rotation counts 1 cm a 0.1 rad), at the last linearisation."""
        self._anchor = np.asarray(anchor, dtype=float).copy()
        palm = ik.assembly.palm_link
        self._wanted = {name: ik.forward(getattr(plan, name), [palm])[palm] for name in FOLLOWED
                        if getattr(plan, name) is not None}
        self._linearised(plan, self._anchor)

    def _linearised(self, plan: GraspPlan, position: np.ndarray, newton_steps: int = 3) -> None:
        """Linearise at `plan` for the object at `position`, each configuration first brought back (Newton steps)
        onto the palm pose the plan wants there: the linear steps' small errors do not pile up, and what is left
        after them is the arm not reaching (`strayed`)."""
        from scipy.spatial.transform import Rotation

        moved, self._gains, self.strayed = {}, {}, {}
        for name, wanted in self._wanted.items():
            q = getattr(plan, name).copy()
            for step in range(newton_steps):
                gain, here = self._inverse_jacobian(q)
                error = np.concatenate([wanted[:3, 3] + (position - self._anchor) - here[:3, 3],
                                        Rotation.from_matrix(wanted[:3, :3] @ here[:3, :3].T).as_rotvec()])
                off = float(np.linalg.norm(error[:3]) + 0.1 * np.linalg.norm(error[3:]))
                if off < 1e-4 or step == newton_steps - 1:
                    break
                q[self.arm] = np.clip(q[self.arm] + gain @ error, self.ik.lower[self.arm], self.ik.upper[self.arm])
            if off > self.config.follow_tolerance:
                self.strayed[name] = off
            moved[name], self._gains[name] = q, gain
        self._base, self._position = replace(plan, **moved), position.copy()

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

    def _shifted(self, base: GraspPlan, displacement: np.ndarray) -> GraspPlan:
        twist = np.concatenate([displacement, np.zeros(3)])
        moved = {}
        self.limited = ""
        for name, gain in self._gains.items():
            q = getattr(base, name).copy()
            wanted = q[self.arm] + gain @ twist
            q[self.arm] = np.clip(wanted, self.ik.lower[self.arm], self.ik.upper[self.arm])
            if not self.limited and not np.allclose(q[self.arm], wanted, rtol=0.0, atol=1e-9):
                self.limited = name
            moved[name] = q
        return replace(base, **moved)

    def rates(self, velocity: np.ndarray) -> dict[str, np.ndarray]:
        """Per followed configuration, its joint velocity (all joints) while the object moves at `velocity`."""
        twist = np.concatenate([velocity, np.zeros(3)])
        out = {}
        for name, gain in self._gains.items():
            rate = np.zeros(len(self.ik.joint_names))
            rate[self.arm] = gain @ twist
            out[name] = rate
        return out

    def ahead(self, position: np.ndarray) -> GraspPlan:
        """The plan for the object at `position` by the current linearisation alone (a look ahead, which leaves
        the linearisation where `at` put it)."""
        return self._shifted(self._base, np.asarray(position, dtype=float) - self._position)

    def at(self, position: np.ndarray) -> GraspPlan:
        """The plan for the object at `position` (base frame); `limited` then names the first configuration
        whose arm joints hit a limit on the way there ("" if none did)."""
        displacement = np.asarray(position, dtype=float) - self._position
        while (distance := np.linalg.norm(displacement)) > self.config.relinearise:  # small steps: the model is linear
            step = displacement * self.config.relinearise / distance
            self._linearised(self._shifted(self._base, step), self._position + step)
            displacement = displacement - step
        return self._shifted(self._base, displacement)


class ObjectFollower:
    """Keeps an executing grasp on a moving object: the object's motion from its tracked positions, and once an
    attempt starts, its plan moved to the object's predicted position every control cycle through the followed
    phases. From the reach on the velocity is frozen: the closing hand hides the object, and once lifted the
    tracked object is the hand's own motion (followed, it would lift itself without end)."""

    def __init__(self, ik: WholeBodyIK, config: FollowConfig = FollowConfig()):
        self.ik, self.config = ik, config
        self.motion = ObjectMotion(config)
        self.plan: FollowedPlan | None = None
        self._path_checked, self._resting = -math.inf, False

    def seen(self, stamp_ns: int, position: np.ndarray) -> None:
        self.motion.add(stamp_ns, position)

    def ready(self) -> bool:
        """Whether the object's motion is known (a plan may start)."""
        return self.motion.velocity() is not None

    def followable(self, plan: GraspPlan, anchor: np.ndarray) -> str:
        """Why `plan`, made for the object at `anchor`, could not follow it for `plan_horizon_s` at its
        velocity ("" if it could): a grasp at the edge of the arm's reach, where the object is going, is no
        grasp to start on a moving object."""
        velocity = self.motion.velocity()
        if velocity is None or not np.linalg.norm(velocity) * self.config.plan_horizon_s > self.config.relinearise:
            return ""
        trial = FollowedPlan(self.ik, plan, anchor, self.config)
        trial.at(np.asarray(anchor, dtype=float) + velocity * self.config.plan_horizon_s)
        reason = (f"the {trial.limited} at a joint limit" if trial.limited else
                  ", ".join(f"the {name}'s palm {1e3 * off:.0f} mm off" for name, off in trial.strayed.items()))
        if not reason:
            return ""
        travel = 100 * np.linalg.norm(velocity) * self.config.plan_horizon_s
        return f"cannot follow the object for {self.config.plan_horizon_s:.0f} s ({travel:.0f} cm): {reason}"

    def start(self, plan: GraspPlan, anchor: np.ndarray) -> None:
        """An attempt on `plan`, made for the object at `anchor` (base frame)."""
        self.plan = FollowedPlan(self.ik, plan, anchor, self.config)
        self._path_checked, self._resting = -math.inf, False

    def reset(self) -> None:
        """After a failed attempt: the object's motion as seen from now on."""
        self.motion, self.plan = ObjectMotion(self.config), None
        self._path_checked, self._resting = -math.inf, False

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
        (`out_of_reach`, the hand backed off from the last plan that could be followed) instead of a refused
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

