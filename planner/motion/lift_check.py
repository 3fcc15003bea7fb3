"""The lift check: what execution does with a grasp, in a grasp world (core.grasp_world; the twin's is
sim_twin.grasp_world.TwinGraspWorlds), beside the gravity-off harness (sim_twin/harness.py).

The object rests on the table in front of the arm (gravity on); the grasp,
given in the object frame, is planned with the whole-body IK (pre-grasp,
grasp, lift, retreat) and run by the pipeline's own executor
(planner/motion/grasp_execution.py) through the world's arm and hand drivers,
cycle by cycle: approach, contact-seeking close against the drives' effort
caps, slow 10 cm lift, 2 s hold. A grasp is lift-valid when the executor
calls it held and the object is up by more than `min_rise`. A harness-valid
grasp can fail here (from below the table; fingers that push the object away
as they close; a hold that slips under gravity): this is the verdict the
pipeline's pick success follows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.grasp_world import GraspWorlds
from core.objects import ObjectShape, write_obj_pieces
from core.robots.limits import JointLimits
from core.safety import CommandError, SafetyConfig, palm_workspace_check
from planner.motion.config import ExecutionConfig, GraspPlanConfig
from planner.motion.grasp_execution import (
    TERMINAL, GraspExecutor, GraspPlan, Phase, PlanningError, finger_of_joints, hand_target, plan_grasp,
    with_clear_path,
)
from planner.motion.trajectory import OnlineTrajectory
from planner.motion.whole_body_ik import WholeBodyIK


@dataclass(frozen=True)
class LiftCheckConfig:
    place_xy: tuple[float, float] = (0.5, 0.0)
    """Where the object rests (base frame, m)."""
    yaws: tuple[float, ...] = (0.0, 1.5707963, 3.1415927, -1.5707963)
    """The object's turns about z tried in order until the arm can plan the grasp (a grasp in the object frame
    comes from any side; the arm reaches only some): the grasp is judged where it can be executed."""
    control_hz: float = 120.0
    plan: GraspPlanConfig = GraspPlanConfig()
    """How the grasp is planned when no plan is given (the motion node's)."""
    execution: ExecutionConfig = ExecutionConfig()
    """How the executor runs it (the motion node's)."""
    min_rise: float = 0.05
    """m the object must be up at the end."""
    timeout_s: float = 30.0
    """Simulated seconds for the whole attempt."""


@dataclass(frozen=True)
class LiftResult:
    success: bool
    outcome: str
    """lifted | unplannable (no whole-body plan: through the table, out of reach) | no_contact | slipped |
    timeout | fault (a command the drivers' guards refused) | dropped (the executor held it, the object is
    not up)."""
    reason: str
    rise: float
    """m the object rose by the end (0 when not attempted)."""
    phases: tuple[str, ...] = ()
    lifted_with: tuple[str, ...] = ()
    """Fingertip links of the fingers blocked as the lift began (empty: no lift)."""
    held_with: tuple[str, ...] = ()
    """Those blocked at the end of the hold (empty: not held)."""
    pushed: float = 0.0
    """m the object moved across the table from where it rested until the lift began (or the attempt ended):
    a close that shoves the object holds it by luck, if at all."""
    approach_pushed: float = 0.0
    """m it had moved when the close began: the hand brushed it on the way in (a grasp whose approach passes
    that close topples a tall object in one run and not in the next)."""
    approach_tilt: float = 0.0
    """rad: the most the object tipped from its resting orientation before the close began. A brush on the
    way in that rocks the object back onto its base here knocked the real one over (box_012 rocked 2 deg
    in the prediction and fell over in the twin; cylinder_015 9 deg and rolled off the table)."""


class LiftCheck:
    """One arm + hand assembly; `__call__` runs a grasp on an object in a fresh world from `worlds`."""

    def __init__(self, assembly, worlds: GraspWorlds, config: LiftCheckConfig = LiftCheckConfig()):
        self.assembly, self.worlds, self.config = assembly, worlds, config
        self.ik = WholeBodyIK(assembly)
        self.fingers = finger_of_joints(self.ik)
        self.limits = JointLimits.from_joints(assembly.joints)
        self.workspace = palm_workspace_check(assembly, SafetyConfig().workspace)

    def palm_target(self, object_pose: np.ndarray, wrist_pose: np.ndarray, joints: dict[str, float]):
        """The grasp (hand root at `wrist_pose` in the object frame, `joints` by name) as a whole-body IK target."""
        ik, hand = self.ik, self.assembly.hand.config
        q = ik.home.copy()
        for name, value in joints.items():
            q[ik.joint_names.index(name)] = value
        frames = ik.forward(q, [hand.root_link, self.assembly.palm_link])
        palm = object_pose @ wrist_pose @ np.linalg.inv(frames[hand.root_link]) @ frames[self.assembly.palm_link]
        return hand_target(ik, palm, q[[ik.joint_names.index(n) for n in ik.hand_joints]])

    def __call__(self, shape: ObjectShape, wrist_pose: np.ndarray, joints: dict[str, float],
                 place_xy: tuple[float, float] | None = None, yaws: tuple[float, ...] | None = None,
                 plan: GraspPlan | None = None) -> LiftResult:
        """The grasp (hand root at `wrist_pose` in the object frame) on `shape` resting at `place_xy` turned by
        each of `yaws` in turn until plannable (default: the config's). With `plan` (whole-body configurations
        from its start on), that plan is run as it is, from its start, at the first yaw: the attempt the
        planner is about to make, path included."""
        c = self.config
        why = []
        for yaw in c.yaws if yaws is None else yaws:
            world = self.worlds(shape, c.place_xy if place_xy is None else place_xy, yaw,
                                None if plan is None else plan.start)
            start = world.object_pose()
            if plan is not None:
                break
            try:
                plan = plan_grasp(self.ik, self.palm_target(start, np.asarray(wrist_pose, float), joints),
                                  world.qpos(), c.plan)
            except PlanningError as exc:
                why.append(f"yaw {yaw:+.2f}: {exc}")
                continue
            plan, blocked = with_clear_path(plan, self.ik.joint_names, self.workspace, self.ik.clearance)
            if not blocked:
                break
            why.append(f"yaw {yaw:+.2f}: path {blocked}")
            plan = None
        else:
            return LiftResult(False, "unplannable", "; ".join(why), 0.0)
        dt = 1.0 / c.control_hz
        hand = self.assembly.hand.config
        executor = GraspExecutor(plan, OnlineTrajectory(self.limits, dt, world.qpos()), len(self.assembly.arm.config.joint_names),
                                 self.fingers, c.execution, tuple(hand.fingertip_links), hand.thumb_tip)
        t = 0.0
        executor.start(0.0)
        pushed = approach_pushed = None
        approach_tilt = 0.0
        while executor.phase not in TERMINAL and t < c.timeout_s:
            if approach_pushed is None and executor.phase in (Phase.CLOSE, Phase.RETREAT, Phase.RETURN, Phase.ABORTED):
                approach_pushed = float(np.linalg.norm(world.object_pose()[:2, 3] - start[:2, 3]))
            if approach_pushed is None:
                up = float(np.clip(world.object_pose()[:3, 2] @ start[:3, 2], -1.0, 1.0))
                approach_tilt = max(approach_tilt, float(np.arccos(up)))
            if pushed is None and executor.phase == Phase.LIFT:
                pushed = float(np.linalg.norm(world.object_pose()[:2, 3] - start[:2, 3]))
            q = executor.update(t, world.qpos())
            try:  # the drivers' guards, as on the robot: a refused command is a fault that ends the attempt
                world.command(q)
            except CommandError as exc:
                executor.update(t, world.qpos(), fault=f"command rejected: {exc}")
                break
            world.step(dt)
            t += dt
        end = world.object_pose()
        rise = float(end[2, 3] - start[2, 3])
        moved = float(np.linalg.norm(end[:2, 3] - start[:2, 3]))
        pushed = moved if pushed is None else pushed
        found = dict(phases=tuple(tr.target.value for tr in executor.transitions), lifted_with=executor.lifted_with,
                     held_with=executor.held_with, pushed=pushed,
                     approach_pushed=moved if approach_pushed is None else approach_pushed, approach_tilt=approach_tilt)
        outcome = executor.outcome
        if outcome is None:  # still running when the check's time ran out
            why = executor.failure_reason or (executor.transitions[-1].reason if executor.transitions else "")
            return LiftResult(False, executor.failure or "timeout", why, rise, **found)
        if outcome.verdict == "lifted":
            held = rise > c.min_rise
            return LiftResult(held, "lifted" if held else "dropped", outcome.reason, rise, **found)
        return LiftResult(False, outcome.verdict, outcome.reason, rise, **found)


class LiftPrediction:
    """The lift check as the planner's look-ahead: the grasp simulated on the solid perception completed from
    one view (perception.shape_completion.view_hull), before the arm moves. On the pipeline's candidates
    (bench/candidate_lifts.py) it predicted the lift on the true object with an ROC AUC of 0.86; 88 % of the
    candidates it passed lifted. It simulates in the worlds it is given (the twin's physics: on the twin that
    is the world's own engine, on a robot it is a model of it)."""

    def __init__(self, assembly, worlds: GraspWorlds, config: LiftCheckConfig = LiftCheckConfig()):
        import tempfile

        self.check = LiftCheck(assembly, worlds, config)
        self._folder = tempfile.TemporaryDirectory(prefix="tro_view_hull_")
        self.shape: ObjectShape | None = None
        self.centre = np.zeros(3)

    def set_object(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        """The solid (base frame, resting on the table) the next predictions grasp."""
        self.set_parts([(vertices, triangles)])

    def set_parts(self, parts: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """A solid of convex parts (base frame, resting on the table: perception.shape_completion.view_parts)
        for the next predictions."""
        import hashlib
        from pathlib import Path

        parts = [(np.asarray(v, dtype=float), np.asarray(f)) for v, f in parts]
        digest = hashlib.sha256(b"".join(v.tobytes() + f.tobytes() for v, f in parts)).hexdigest()[:16]
        path = write_obj_pieces(Path(self._folder.name) / f"hull_{digest}.obj", parts)
        self.shape = ObjectShape("perceived", "mesh", mesh_path=str(path), convex_parts=True)
        # the mesh object's frame: its vertices' mean, base axes (core.objects.triangle_mesh)
        self.centre = np.concatenate([v for v, _ in parts]).mean(0)

    def set_sphere(self, centre: np.ndarray, radius: float) -> None:
        """A ball (base frame, resting on the table) for the next predictions: it rolls when pushed."""
        self.shape = ObjectShape("perceived", "sphere", size=(float(radius),))
        self.centre = np.asarray(centre, dtype=float)

    def __call__(self, wrist_base: np.ndarray, joints: dict[str, float], plan: GraspPlan | None = None) -> LiftResult:
        """The grasp with its hand root at `wrist_base` (base frame) on the solid; with `plan`, by that plan
        (the one the arm would run: its approach can knock the object over where a fresh plan's does not)."""
        if self.shape is None:
            raise ValueError("no object: set_object first")
        in_hull = np.asarray(wrist_base, dtype=float).copy()
        in_hull[:3, 3] -= self.centre
        return self.check(self.shape, in_hull, joints, place_xy=(float(self.centre[0]), float(self.centre[1])), yaws=(0.0,),
                          plan=plan)
