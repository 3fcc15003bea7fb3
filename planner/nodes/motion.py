"""The motion graph node: grasp candidates (object frame) + tracked object pose + joint states -> whole-body IK
ranking -> lift prediction on the completed solid -> grasp plan -> execution state machine -> Ruckig at
control rate -> arm and hand targets, checked by the same command guard the drivers run. Every ranking and
phase change goes to /status. The control cycle runs on each arm state (read -> update -> write, clocked by
the driver), so a stalled driver or simulator never receives a target the trajectory reached while it was
not looking."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.messages import GraspCandidates, JointState, JointTargets, Level, PointCloud, Transforms
from core.node import END_OF_INPUT, Node
from planner.motion.config import ExecutionConfig, FollowConfig, GraspPlanConfig


@dataclass(frozen=True)
class MotionParams:
    robot: str = "xarm7"
    hand: str = "leap"
    control_hz: float = 120.0
    """The arm state's rate: one control cycle (trajectory step, targets out) per arm state received."""
    object_frame: str = "object"
    """child frame of the object's pose in the object_pose Transforms (the tracker's, or the twin's truth)."""
    plan: GraspPlanConfig = GraspPlanConfig()
    """How each grasp is planned: pre-grasp back-off, pre-shape, squeeze, lift height."""
    execution: ExecutionConfig = ExecutionConfig()
    """How it is executed: the contact-seeking close, the lift, the hold, slip detection."""
    attempts: int = 1
    """Grasps to execute before giving up."""
    replans: int = 4
    """Candidate sets in a row with nothing executable before giving up (each a new sampling of a new view)."""
    rest_s: float = 0.4
    """Plan only once the tracked object has stayed within rest_tolerance for this long, on candidates from a
    frame taken since: after a failed attempt, the disturbed object has come to rest and been seen again."""
    rest_tolerance: float = 0.005
    wait_s: float = 15.0
    """Waiting this long for an object at rest to plan on (it fell off the table, rolls, is out of view) ends
    the run with the verdict object_lost."""
    end_run: bool = False
    """Declare the run over after the verdict (the supervisor stops the graph): a twin episode ends by itself."""
    predict_lift: bool = False
    """Before executing a candidate, simulate its lift on the solid completed from the object's cloud
    (perception.shape_completion.view_parts, or resting_sphere for a ball; planner.motion.lift_check
    .LiftPrediction in the twin) and skip it when it drops there; needs the object_cloud and tf inputs. When
    no candidate of predict_sets sets in a row passes, the one of the last set that came closest in its
    simulation is executed anyway."""
    predict_limit: int = 6
    """Candidates of one set simulated at most (about a second each on one core)."""
    predict_max_push: float = 0.05
    """m: a predicted hold for which the close shoved the solid further across the table than this does not
    count (held by luck: the twin's capsule, held on its solid after an 8 cm shove, fell and rolled away; a
    good side grasp of the cylinder pushes it 2-3 cm)."""
    predict_max_approach_tilt: float = 0.0175
    """rad: likewise for a hold whose approach tipped the solid more than this before the close (the hand
    brushing it on the way in; planner.motion.lift_check.LiftResult.approach_tilt): the solid rocks back, the
    real object falls over."""
    predict_needs_thumb: bool = True
    """A predicted hold counts only if the thumb was among the fingers blocked when the lift began: the executor
    lifts without it rather than let go, and a hold on the solid after that is luck (seed 1's cylinder_021: the
    solid held by two fingers, the true cylinder slipped out and rolled off the table)."""
    predict_approach_clearance: float = 0.001
    """m: before simulating a candidate, the open hand on its way to the pre-grasp must pass the completed
    solid's points at least this far (planner.motion.object_clearance), else it is approached from above its
    pre-grasp, and skipped when that passes as close. On the failed episodes' attempts the hand passed the
    solid by -9.4 to 0.1 mm where it knocked the real object over before the close (6 of 6), by 1.5 to 8.7 mm
    where it did not (4 of 4): the pre-grasp's open fingers are meant to be near the object."""
    predict_depart_clearance: float = 0.03
    """m: a hand that starts nearer the completed solid than this (home's fingers hang 14 cm over the table's
    near edge; a standing bottle there is 1 cm below them) first rises palm up by the plan's depart height
    (planner.motion.grasp_execution.via_departure), then comes via the raised pre-grasp: the first sideways
    move from just above it knocked the bottle over, its solid passed by a few millimetres."""
    predict_sets: int = 2
    """Candidate sets in a row without a predicted hold before executing the closest anyway (each set is a new
    sampling; an attempt predicted to fail knocks the object over as often as not)."""
    camera_frame: str = "camera_depth_optical_frame"
    """The camera's frame in the tf input: the completion mirrors the cloud across its line of sight."""
    follow: FollowConfig | None = None
    """The object may be moving (a conveyor): plan once its velocity is known instead of waiting for it to
    rest, and re-target the trajectory every cycle to the plan moved with the object's predicted position
    (planner.motion.moving_target) through the approach, the reach, the close and the lift; the velocity is
    frozen once the reach begins (the hand then hides the object). None: plan only on an object at rest."""


PREDICTED_NEARNESS = {"lifted": 4, "dropped": 3, "slipped": 2, "timeout": 1}
"""How near a prediction not counted came to a hold (a hold after a shove first; a missing outcome: not at
all), then the less pushed; after an approach that leaves the object standing (a failed attempt that knocks
it over leaves the next one a harder object)."""


def held_by_luck(result, params: MotionParams, thumb: str | None) -> str:
    """Why a hold predicted on the completed solid (planner.motion.lift_check.LiftResult) does not count, "" when
    it does: the close shoved the solid further than predict_max_push, the approach tipped it more than
    predict_max_approach_tilt, or the lift began without the thumb (predict_needs_thumb)."""
    if not result.success:
        return ""
    if result.pushed > params.predict_max_push or result.approach_tilt > params.predict_max_approach_tilt:
        return (f"after shoving the object {1e3 * result.pushed:.0f} mm (tipped "
                f"{np.degrees(result.approach_tilt):.1f} deg on the way in)")
    if params.predict_needs_thumb and thumb is not None and thumb not in result.lifted_with:
        return f"after a close that ended without the thumb ({', '.join(result.lifted_with)})"
    return ""


class MotionNode(Node):
    """The final verdict goes to /status as event `verdict`, "<outcome>: <why>", outcome one of lifted,
    no_feasible_grasp, no_contact, slipped, timeout, fault, object_lost, out_of_reach (a moving object)."""

    Params = MotionParams
    inputs = {"arm_state": JointState, "hand_state": JointState, "grasps": GraspCandidates, "object_pose": Transforms,
              "object_cloud": PointCloud, "tf": Transforms}
    outputs = {"arm_targets": JointTargets, "hand_targets": JointTargets}

    def start(self) -> None:
        from core.robots.description import load_assembly
        from core.robots.limits import JointLimits
        from core.safety import CommandGuard, SafetyConfig, palm_workspace_check
        from planner.motion.grasp_execution import finger_of_joints
        from planner.motion.whole_body_ik import WholeBodyIK

        p = self.params
        self.assembly = load_assembly(p.hand, p.robot)
        self.ik = WholeBodyIK(self.assembly)
        self.fingers = finger_of_joints(self.ik)
        self.limits = JointLimits.from_joints(self.assembly.joints)
        self.guard = CommandGuard(self.limits, SafetyConfig(), palm_workspace_check(self.assembly, SafetyConfig().workspace))
        self.arm_names = tuple(self.assembly.arm.config.joint_names)
        self.hand_names = tuple(self.assembly.hand.config.joint_names)
        self.measured: dict[str, np.ndarray] = {}
        self.grasps: GraspCandidates | None = None
        self.object_pose: np.ndarray | None = None
        self.object_stamp_ns = 0
        self.rest: tuple[int, np.ndarray] | None = None
        """(since when, where) the tracked object has stayed within rest_tolerance."""
        self.executor = None
        self.executed: tuple[int, np.ndarray] | None = None
        """(stamp of the newest candidate set looked at, palm pose in the object's frame) of the executed grasp."""
        self.attempts = 0
        self.unplannable = 0
        """Candidate sets in a row with nothing executable."""
        self.fresh_after_ns = 0
        """Plan only on candidates stamped at or after this."""
        self.cloud: np.ndarray | None = None
        self.camera: np.ndarray | None = None
        self.unpredicted = 0
        """Candidate sets in a row of which no candidate was predicted to lift."""
        self.follower = None
        """planner.motion.moving_target.ObjectFollower, when the object may move."""
        if p.follow is not None:
            from planner.motion.moving_target import ObjectFollower

            self.follower = ObjectFollower(self.ik, p.follow)
        self.predictor = None
        if p.predict_lift:
            from planner.motion.lift_check import LiftCheckConfig, LiftPrediction
            from sim_twin.grasp_world import TwinGraspWorlds

            from core.robots.hand_model import HandModel
            from planner.motion.object_clearance import HandObjectClearance

            self.predictor = LiftPrediction(self.assembly, TwinGraspWorlds(self.assembly, control_hz=p.control_hz),
                                            LiftCheckConfig(control_hz=p.control_hz, plan=p.plan, execution=p.execution))
            self.object_clearance = HandObjectClearance(self.ik, HandModel(load_assembly(p.hand)))
        self.verdict: str | None = None
        self.waiting_since: float | None = None
        """Control-clock time since the node has been waiting to plan (None while an attempt runs)."""
        self.cycles = 0
        """Control cycles since start: the node's clock (cycles / control_hz), the driver's pace rather than the
        wall's, so phase durations (closing, settling) mean the same in a slowed-down simulation."""

    def on_message(self, port: str, message) -> None:
        if port in ("arm_state", "hand_state"):
            self.measured[port] = np.asarray(message.position)
            if port == "arm_state":  # the control cycle is clocked by the arm's state: read -> update -> write
                self._control()
        elif port == "grasps":
            self.grasps = message
        elif port == "object_cloud":
            self.cloud = np.asarray(message.points, dtype=float)
        elif port == "tf":
            for t in message.transforms:
                if t.child == self.params.camera_frame:
                    self.camera = np.asarray(t.matrix)[:3, 3]
        elif port == "object_pose":
            for t in message.transforms:
                if t.child == self.params.object_frame:
                    self.object_pose, self.object_stamp_ns = np.asarray(t.matrix), message.stamp_ns
                    where = self.object_pose[:3, 3]
                    if self.follower is not None:
                        self.follower.seen(message.stamp_ns, self.object_pose)
                    if self.rest is None or np.linalg.norm(where - self.rest[1]) > self.params.rest_tolerance:
                        self.rest = (message.stamp_ns, where.copy())

    def _q(self) -> np.ndarray | None:
        if "arm_state" not in self.measured or "hand_state" not in self.measured:
            return None
        return np.concatenate([self.measured["arm_state"], self.measured["hand_state"]])

    def _targets(self, grasps: GraspCandidates, pose: np.ndarray, which=None) -> list:
        """IK targets of the candidates `which` (all by default) for the object at `pose`."""
        from planner.motion.grasp_execution import hand_target

        palm = grasps.link_names.index(self.assembly.palm_link)
        order = [grasps.joint_names.index(n) for n in self.ik.hand_joints]
        return [hand_target(self.ik, pose @ grasps.link_poses[k, palm], grasps.joints[k][order])
                for k in (range(len(grasps.joints)) if which is None else which)]

    def _palm(self, grasps: GraspCandidates, k: int) -> np.ndarray:
        """Candidate k's palm pose in the object's frame."""
        return grasps.link_poses[k, grasps.link_names.index(self.assembly.palm_link)]

    def _ready_to_plan(self) -> bool:
        from planner.motion.grasp_execution import Phase

        idle = self.executor is None or self.executor.phase == Phase.FAILED
        if self.verdict is not None or not idle or self.grasps is None or self.rest is None:
            return False
        if self.follower is not None:  # moving or not: once its velocity is known
            return self.follower.ready() and self.grasps.stamp_ns >= self.fresh_after_ns
        at_rest = self.object_stamp_ns - self.rest[0] >= self.params.rest_s * 1e9
        return at_rest and self.grasps.stamp_ns >= max(self.fresh_after_ns, self.rest[0])

    def _final(self, outcome: str, why: str) -> None:
        self.verdict = outcome
        self.io.report(Level.INFO if outcome == "lifted" else Level.ERROR, "verdict", f"{outcome}: {why}")
        if self.params.end_run:
            self.io.report(Level.INFO, END_OF_INPUT, f"verdict {outcome}: the run is over")

    def _plan(self, now: float, q: np.ndarray) -> None:
        """Rank the newest candidates and start executing the best plannable one."""
        from collections import Counter

        from planner.motion.grasp_execution import GraspExecutor
        from planner.motion.trajectory import OnlineTrajectory
        from planner.motion.whole_body_ik import rank_grasps

        p, grasps = self.params, self.grasps
        targets = self._targets(grasps, self.object_pose)
        ranked = rank_grasps(self.ik, targets, q)
        for r in ranked:
            self.io.report(Level.INFO, "grasp_ranking", f"candidate {r.index}: score {r.score:.3f}: {r.why}")
        why = Counter(r.why.split(":")[1].strip() if r.why.startswith("infeasible") else "" for r in ranked)
        chosen = self._choose(self._plannable(ranked, targets, q, p.plan, why), grasps, why, q)
        if chosen == "wait":
            return
        if chosen is not None:
            r, plan = chosen
            self.attempts += 1
            self.unplannable = 0
            trajectory = OnlineTrajectory(self.limits, 1.0 / p.control_hz, q)
            self.executor = GraspExecutor(plan, trajectory, len(self.arm_names), self.fingers, p.execution,
                                          finger_names=tuple(self.assembly.hand.config.fingertip_links),
                                          thumb=self.assembly.hand.config.thumb_tip, following=self.follower is not None)
            if self.follower is not None:
                self.follower.start(plan, self.object_pose)
            self.executed = (grasps.stamp_ns, self._palm(grasps, r.index))
            self.executor.start(now, float(self.object_pose[2, 3]))
            self.stamp0, self.cycle = self.io.now_ns(), 0
            self.guard.reset(self.arm_names + self.hand_names, q, self.stamp0 / 1e9)
            self.io.report(Level.INFO, "grasp_selected", f"candidate {r.index} (seed {r.result.seed}), "
                                                         f"attempt {self.attempts} of {p.attempts}")
            return
        self.unplannable += 1
        summary = ", ".join(f"{n} {k or 'other'}" for k, n in why.most_common() if k)
        self.io.report(Level.WARNING, "no_feasible_grasp", f"none of {len(ranked)} candidates can be executed "
                                                           f"({summary}); set {self.unplannable} of {p.replans}")
        self.fresh_after_ns = grasps.stamp_ns + 1  # wait for the next sampling
        if self.unplannable >= p.replans:
            self._final("no_feasible_grasp", f"{p.replans} candidate sets in a row, none executable (last: {summary})")

    def _plannable(self, ranked, targets, q, config, why):
        """(ranking, plan) of each candidate in ranked order whose plan and path are clear; the reasons of the
        others counted in `why`."""
        from planner.motion.grasp_execution import PlanningError, plan_grasp, with_clear_path

        for r in ranked:
            if not np.isfinite(r.score):
                return
            try:
                plan = plan_grasp(self.ik, targets[r.index], q, config)
            except PlanningError as exc:
                self.io.report(Level.WARNING, "grasp_unplannable", f"candidate {r.index}: {exc}")
                why[f"{exc.stage} {exc.result.reason.split(':')[0]}"] += 1
                continue
            plan, blocked = with_clear_path(plan, self.ik.joint_names, self.guard.workspace, self.ik.clearance)
            if blocked:
                self.io.report(Level.WARNING, "grasp_unplannable", f"candidate {r.index}: path {blocked}")
                why["path"] += 1
                continue
            stuck = self.follower.followable(plan, self.object_pose) if self.follower is not None else ""
            if stuck:
                self.io.report(Level.WARNING, "grasp_unplannable", f"candidate {r.index}: {stuck}")
                why["cannot follow"] += 1
                continue
            yield r, plan

    def _choose(self, plannable, grasps: GraspCandidates, why, q: np.ndarray):
        """The first plannable candidate; with predict_lift, the first whose lift simulated on the completed
        solid holds (at most predict_limit simulated), else "wait" for the next set, and after predict_sets
        sets the one whose simulation came closest. None: nothing plannable (the reasons counted in `why`)."""
        import time

        if self.predictor is None:
            return next(plannable, None)
        if self.cloud is None or self.camera is None:
            self.io.report(Level.WARNING, "lift_prediction", "no object cloud or camera pose yet: not predicting")
            return next(plannable, None)
        from perception.shape_completion import completed_points, resting_sphere, view_parts
        from planner.motion.grasp_execution import via_raised_pregrasp

        ball = resting_sphere(self.cloud)
        if ball is not None:
            self.predictor.set_sphere(*ball)
        else:
            self.predictor.set_parts(view_parts(self.cloud, self.camera))
        solid = completed_points(self.cloud, self.camera)
        depart = self._departure(q, solid)
        closest, tried, start = None, 0, time.perf_counter()
        for r, plan in plannable:
            if tried >= self.params.predict_limit:
                break
            k = r.index
            plan, brush = self._clear_of_object(plan, solid, depart)
            if brush:
                self.io.report(Level.INFO, "lift_prediction", f"candidate {k}: {brush}: not simulated")
                why["brushes the object"] += 1
                continue
            tried += 1
            wrist = self.object_pose @ grasps.wrist_poses[k]
            joints = dict(zip(grasps.joint_names, map(float, grasps.joints[k])))
            result = self._predict(k, wrist, joints, plan, "")
            brushed = result.success and result.approach_tilt > self.params.predict_max_approach_tilt
            via = via_raised_pregrasp(plan, self.ik.joint_names, self.guard.workspace, self.ik.clearance) if brushed else None
            if via is not None:  # the same grasp approached from above its pre-grasp: clear of the object's side?
                tried += 1
                result, plan = self._predict(k, wrist, joints, via, " from above"), via
            luck = held_by_luck(result, self.params, self.assembly.hand.config.thumb_tip)
            if luck:
                self.io.report(Level.INFO, "lift_prediction", f"candidate {k}: held only {luck}: not counted")
            elif result.success:
                self.unpredicted = 0
                self.io.report(Level.INFO, "lift_predicted", f"candidate {k}: held on the completed solid, "
                                                             f"{tried} simulated in {time.perf_counter() - start:.1f} s")
                return r, plan
            nearness = (result.approach_tilt <= self.params.predict_max_approach_tilt,
                        PREDICTED_NEARNESS.get(result.outcome, 0), -result.pushed)
            if closest is None or nearness > closest[0]:
                closest = (nearness, r, plan)
        if closest is None:
            return None
        self.unpredicted += 1
        if self.unpredicted < self.params.predict_sets:
            self.io.report(Level.WARNING, "lift_prediction", f"none of {tried} candidates held on the completed solid: "
                                                             f"waiting for the next set ({self.unpredicted} of "
                                                             f"{self.params.predict_sets})")
            self.fresh_after_ns = grasps.stamp_ns + 1
            return "wait"
        self.unpredicted = 0
        _, r, plan = closest
        self.io.report(Level.WARNING, "lift_prediction", f"none held on the completed solid in {self.params.predict_sets} "
                                                         f"sets: executing the closest of the last (candidate {r.index})")
        return r, plan

    def _switch(self, q: np.ndarray) -> None:
        """During the approach to a moving object, once per newer candidate set: its grasp nearest the executed
        one within the switch bounds (FollowConfig.switch_*) replaces it if its plan is clear, could follow the
        object and moves no arm joint further than a bounded step (the closed loop's newest update of the same
        grasp; the lift prediction the executed grasp passed stands for it)."""
        from planner.motion.grasp_execution import PlanningError, plan_grasp, with_clear_path
        from planner.motion.moving_target import switch_candidates, switch_step

        f, grasps = self.params.follow, self.grasps
        palm = self.executed[1]
        self.executed = (grasps.stamp_ns, palm)
        if f.switch_shift <= 0:
            return
        near = switch_candidates(palm, [self._palm(grasps, k) for k in range(len(grasps.joints))], f)[:f.switch_tries]
        for k, target in zip(near, self._targets(grasps, self.object_pose, near)):
            try:
                plan = plan_grasp(self.ik, target, q, self.params.plan)
            except PlanningError:
                continue
            plan, blocked = with_clear_path(plan, self.ik.joint_names, self.guard.workspace, self.ik.clearance)
            why = (f"path {blocked}" if blocked else self.follower.followable(plan, self.object_pose)
                   or switch_step(self.ik, self.executor.plan, plan, f.switch_joint_step))
            if why:
                self.io.report(Level.INFO, "grasp_switch", f"candidate {k} of the newer set not switched to: {why}")
                continue
            self.executor.switch(plan)
            self.follower.start(self.executor.plan, self.object_pose)
            self.executed = (grasps.stamp_ns, self._palm(grasps, k))
            self.io.report(Level.INFO, "grasp_switched", f"candidate {k} of the set stamped {grasps.stamp_ns}: "
                                                         "the newest update of the executed grasp")
            return

    def _departure(self, q: np.ndarray, solid: np.ndarray) -> np.ndarray | None:
        """Where a hand that starts at `q` nearer the completed solid than predict_depart_clearance first rises
        to (planner.motion.grasp_execution.departure); None when it starts clear of it (or cannot rise). The
        same for every candidate of a set: they all start where the arm is."""
        from planner.motion.grasp_execution import departure

        if self.object_clearance.at(q[None], solid)[0] >= self.params.predict_depart_clearance:
            return None
        return departure(self.ik, q, self.params.plan)

    def _clear_of_object(self, plan, solid: np.ndarray, depart: np.ndarray | None):
        """(plan, "") with the plan - rising first to `depart` (a start near the solid), or approached from above
        its pre-grasp - whose open hand passes the completed solid's points by predict_approach_clearance on its
        way to the pre-grasp; else (plan, why)."""
        from planner.motion.grasp_execution import via_departure, via_raised_pregrasp

        limit = self.params.predict_approach_clearance
        if depart is not None:
            departing = via_departure(plan, depart, self.ik.joint_names, self.guard.workspace, self.ik.clearance)
            if departing is not None and self.object_clearance.approach(departing, solid) >= limit:
                return departing, ""
        gap = self.object_clearance.approach(plan, solid)
        if gap >= limit:
            return plan, ""
        via = via_raised_pregrasp(plan, self.ik.joint_names, self.guard.workspace, self.ik.clearance)
        above = self.object_clearance.approach(via, solid) if via is not None else -np.inf
        if above >= limit:
            return via, ""
        from_above = (f"{above * 1e3:.1f} mm from above" if via is not None else
                      "already from above" if plan.approach_via is not None else "no clear path from above")
        return plan, (f"the open hand passes the completed solid by {gap * 1e3:.1f} mm on its way in "
                      f"({from_above}; {limit * 1e3:.1f} mm needed)")

    def _predict(self, k: int, wrist: np.ndarray, joints: dict[str, float], plan, how: str):
        """The lift of candidate k by `plan`, simulated on the completed solid, and reported."""
        result = self.predictor(wrist, joints, plan)
        self.io.report(Level.INFO, "lift_prediction", f"candidate {k}{how}: {result.outcome} on the completed solid "
                                                      f"({result.reason}; object pushed {1e3 * result.pushed:.0f} mm, "
                                                      f"{1e3 * result.approach_pushed:.0f} mm and tipped "
                                                      f"{np.degrees(result.approach_tilt):.1f} deg before the close)")
        return result

    def _control(self) -> None:
        from core.safety import CommandError
        from planner.motion.grasp_execution import Phase

        q = self._q()
        if q is None:
            return
        self.cycles += 1
        now = self.cycles / self.params.control_hz
        if self._ready_to_plan():
            self._plan(now, q)
        elif (self.follower is not None and self.executor is not None and self.executor.phase == Phase.APPROACH
              and self.grasps is not None and self.grasps.stamp_ns > self.executed[0]):
            self._switch(q)
        idle = self.executor is None or self.executor.phase == Phase.FAILED
        if self.verdict is None and idle:
            self.waiting_since = now if self.waiting_since is None else self.waiting_since
            if now - self.waiting_since > self.params.wait_s:
                seen = "no tracked object" if self.follower is not None else "no object at rest in view"
                self._final("object_lost", f"{seen} to plan on for {self.params.wait_s:.0f} s")
        else:
            self.waiting_since = None
        if self.executor is None:
            return
        height = float(self.object_pose[2, 3]) if self.object_pose is not None else None
        if self.follower is not None:
            self.follower.update(self.executor, self.io.now_ns(), now, self.guard.workspace)
        ended = self.executor.outcome
        target = self.executor.update(now, q, height)
        self.cycle += 1
        for tr in self.executor.new_transitions():
            level = Level.ERROR if tr.target.value in ("failed", "aborted") else Level.INFO
            self.io.report(level, f"grasp_{tr.target.value}", f"{tr.source.value} -> {tr.target.value}: {tr.reason}")
        if ended is None and self.executor.outcome is not None and self.verdict is None:
            self._after(self.executor.outcome)
        # in a terminal phase the trajectory rests at its last target, which keeps streaming: the drivers'
        # watchdogs see a live controller, and a hand keeps squeezing what it lifted
        # stamps on the trajectory's clock: one control period apart, whatever the scheduling jitter
        stamp = self.stamp0 + round(self.cycle * 1e9 / self.params.control_hz)
        try:
            checked = self.guard.check(JointTargets(stamp, self.assembly.root_link, self.arm_names + self.hand_names, target),
                                       stamp / 1e9)
        except CommandError as exc:
            self.io.report(Level.ERROR, f"command_rejected:{exc.reason}", str(exc))
            self.executor.update(now, q, height, fault=f"command rejected: {exc}")
            if self.verdict is None:
                self._after(self.executor.outcome)
            return
        n = len(self.arm_names)
        self.io.publish("arm_targets", JointTargets(stamp, self.assembly.root_link, self.arm_names, checked.position[:n]))
        self.io.publish("hand_targets", JointTargets(stamp, self.assembly.root_link, self.hand_names, checked.position[n:]))

    def _after(self, outcome) -> None:
        """The verdict once an attempt ends for good (planner.motion.grasp_execution.Outcome); after a failure
        with attempts left, wait for the object to settle and be seen again."""
        if outcome.verdict in ("lifted", "fault"):
            self._final(outcome.verdict, outcome.reason)
        elif self.attempts >= self.params.attempts:
            self._final(outcome.verdict, f"{outcome.reason} (attempt {self.attempts} of {self.params.attempts})")
        else:
            self.fresh_after_ns = self.io.now_ns()  # candidates from a frame taken after the attempt
            if self.follower is not None:  # and the object's motion as seen after it
                self.follower.reset()

    def on_safe_stop(self, reason: str) -> None:
        if self.executor is not None:
            self.executor.update(self.cycles / self.params.control_hz, self._q(), None, fault=f"safe stop: {reason}")
