"""Whole-body IK, Ruckig trajectories, the command guard and grasp execution in the twin."""

from __future__ import annotations

import numpy as np
import pytest

from core.messages import JointTargets
from core.object_set import named_object
from core.poses import pose_from_xyz_rpy
from core.robots.description import load_assembly
from core.robots.limits import JointLimits
from core.robots.workcell import Workspace
from core.safety import CommandError, CommandGuard, SafetyConfig, palm_workspace_check
from planner.motion.config import FollowConfig, GraspPlanConfig
from planner.motion.grasp_execution import (
    TERMINAL, GraspExecutor, Phase, approach_direction, finger_of_joints, hand_target, plan_grasp,
)
from planner.motion.moving_target import FollowedPlan, ObjectFollower, ObjectMotion, switch_candidates, switch_step
from planner.motion.trajectory import OnlineTrajectory, TrajectoryError, plan
from planner.motion.whole_body_ik import IKTarget, WholeBodyIK, rank_grasps


@pytest.fixture(scope="module")
def assembly():
    return load_assembly("leap", "xarm7")


@pytest.fixture(scope="module")
def ik(assembly):
    return WholeBodyIK(assembly)


def random_reachable(ik: WholeBodyIK, rng: np.random.Generator) -> np.ndarray:
    """A configuration near the ready pose with the hand clear of the table and of the arm."""
    while True:
        q = ik.home.copy()
        q[:7] += rng.uniform(-0.6, 0.6, 7)
        q[7:] = 0.5 * rng.uniform(ik.lower[7:], ik.upper[7:])
        q = np.clip(q, ik.lower, ik.upper)
        frames = ik.forward(q, ik.assembly.hand.link_names)
        if min(f[2, 3] for f in frames.values()) > 0.03 and ik.min_clearance() > 0.01:
            return q


def test_ik_reaches_fk_targets(ik):
    """Seeded as the pipeline seeds it: the arm where it is (home), the fingers from the grasp."""
    rng = np.random.default_rng(7)
    palm = ik.assembly.palm_link
    ok = 0
    for _ in range(200):
        q = random_reachable(ik, rng)
        target = hand_target(ik, ik.forward(q, [palm])[palm], q[7:])
        r = ik.solve(target, ik.home)
        good = r.converged and r.palm_error_m < 1e-3 and r.palm_error_deg < 1.0 and r.max_fingertip_error < 1e-3
        ok += good
        if r.converged:  # converged means within tolerance: the flag is never a wrong answer
            assert good
    assert ok >= 190


def test_ik_checks_only_its_pairs_and_starts_quietly(assembly, capfd):
    """PlaCo's default, every pair of links, it checks at the all-zero pose and prints (each neighbouring link,
    the hand in the table) on every start of a motion node; the IK loads its pruned pairs alone."""
    from core.robots.placo_model import WholeBodyModel

    quiet = WholeBodyIK(assembly)
    assert "self collisions" not in capfd.readouterr().out
    assert len(quiet.pairs) > 0 and len(quiet.robot.distances()) >= len(quiet.pairs)  # each pair's geometries
    assert len(WholeBodyModel(assembly).robot.distances()) == 0  # no pairs given: none checked


def test_ik_reports_failure_not_a_wrong_answer(ik):
    palm = ik.forward(ik.home, [ik.assembly.palm_link])[ik.assembly.palm_link]
    far = palm.copy()
    far[:3, 3] = [2.0, 0.0, 0.4]
    r = ik.solve(IKTarget(far, {}), ik.home)
    assert not r.converged and r.reason.startswith("unreachable")
    under = hand_target(ik, palm, ik.home[7:])
    sunk = IKTarget(under.palm.copy(), {k: v - [0, 0, 0.45] for k, v in under.links.items()}, under.hand_joints)
    sunk.palm[2, 3] -= 0.45
    r = ik.solve(sunk, ik.home)
    assert not r.converged and r.reason.startswith("collision") and "table" in r.reason
    bad = ik.solve(IKTarget(np.full((4, 4), np.nan), {}), ik.home)
    assert not bad.converged and "finite" in bad.reason


def test_ranking_drops_infeasible_and_explains(ik):
    rng = np.random.default_rng(3)
    palm = ik.assembly.palm_link
    near = random_reachable(ik, rng)
    good = hand_target(ik, ik.forward(near, [palm])[palm], near[7:])
    far = IKTarget(good.palm.copy(), {})
    far.palm[:3, 3] = [0.0, 2.0, 0.5]
    ranked = rank_grasps(ik, [far, good], ik.home)
    assert [g.index for g in ranked] == [1, 0]
    assert np.isfinite(ranked[0].score) and "residual" in ranked[0].why
    assert ranked[1].score == float("inf") and ranked[1].why.startswith("infeasible: unreachable")


def test_ruckig_respects_limits_and_retargets_continuously(assembly):
    limits = JointLimits.from_joints(assembly.joints)
    start = np.asarray(assembly.home())
    rng = np.random.default_rng(0)
    goal = np.clip(start + rng.uniform(-1.0, 1.0, len(start)), limits.lower, limits.upper)
    dt = 0.004
    online = OnlineTrajectory(limits, dt, start)
    online.set_target(goal)
    states = [online.state]
    for k in range(2500):
        if k == 60:  # re-target mid-motion, at speed
            online.set_target(np.clip(start - 0.5 * (goal - start), limits.lower, limits.upper))
        states.append(online.step())
        if states[-1].finished and k > 60:
            break
    assert states[-1].finished
    p = np.array([s.position for s in states])
    v = np.array([s.velocity for s in states])
    a = np.array([s.acceleration for s in states])
    tol = 1e-9
    assert (np.abs(v) <= limits.velocity + tol).all() and (np.abs(a) <= limits.acceleration + tol).all()
    assert (np.abs(np.diff(a, axis=0)) / dt <= limits.jerk * (1 + 1e-6)).all()
    assert (p >= limits.lower - tol).all() and (p <= limits.upper + tol).all()
    # continuity across the re-target: position moves by at most v*dt, velocity by at most a*dt
    assert (np.abs(p[61] - p[60]) <= limits.velocity * dt + 1e-9).all()
    assert (np.abs(v[61] - v[60]) <= limits.acceleration * dt + 1e-9).all()
    assert np.abs(v[60]).max() > 0.1  # it really was moving
    offline = plan(limits, start, goal)
    assert offline.duration > 0 and np.allclose(offline.at_time(offline.duration)[0], goal)
    with pytest.raises(TrajectoryError, match="outside the position limits"):
        online.set_target(limits.upper + 1.0)


def test_command_guard_rejects_and_counts(assembly):
    limits = JointLimits.from_joints(assembly.arm.config.joints)
    names = limits.names
    inside = lambda q: "" if q.get("joint1", 0.0) < 0.5 else "palm outside the workspace box"  # noqa: E731
    guard = CommandGuard(limits, SafetyConfig(watchdog_s=0.1), workspace=inside)
    q = np.zeros(7)
    guard.reset(names, q, 0.0)
    assert guard.check(JointTargets(0, "base", names, q + 1e-5), 0.004).position[0] == pytest.approx(1e-5)
    with pytest.raises(CommandError, match="rad/s") as err:
        guard.check(JointTargets(0, "base", names, q + 0.3), 0.008)
    assert err.value.reason == "velocity"
    with pytest.raises(CommandError, match="rad/s"):  # a far target after a pause is still a jump
        guard.check(JointTargets(0, "base", names, q + 0.3), 5.0)
    t = 5.0
    while t < 5.2:  # at rest
        guard.check(JointTargets(0, "base", names, q + 1e-5), t)
        t += 0.004
    position = 1e-5
    with pytest.raises(CommandError, match="rad/s\\^2") as err:  # 0 -> 1.4 rad/s at once: within the velocity
        for _ in range(100):                                   # limit, far beyond the acceleration limit
            guard.check(JointTargets(0, "base", names, np.full(7, position + 1.4 * 0.004)), t)
            position, t = position + 1.4 * 0.004, t + 0.004
    assert err.value.reason == "acceleration"
    rest = position
    for _ in range(60):  # back to rest at the last accepted position
        t += 0.004
        guard.check(JointTargets(0, "base", names, np.full(7, rest)), t)
    velocity = 0.0
    for _ in range(2000):  # approach the workspace edge within the limits: 2 rad/s^2 up to 0.5 rad/s
        t += 0.004
        velocity = min(0.5, velocity + 2.0 * 0.004)
        position += velocity * 0.004
        try:
            guard.check(JointTargets(0, "base", names, np.full(7, position)), t)
        except CommandError as exc:
            assert exc.reason == "workspace"
            break
    else:
        pytest.fail("workspace limit never hit")
    assert guard.rejections == {"velocity": 2, "acceleration": 1, "workspace": 1}
    assert not guard.watchdog_expired(t)
    assert guard.watchdog_expired(t + 0.2)
    clamped = guard.clamp(JointTargets(0, "base", ("joint4",), np.array([9.0])))
    assert clamped.position[0] == pytest.approx(limits.upper[names.index("joint4")])


def side_grasp(ik: WholeBodyIK, xy: tuple[float, float], height: float = 0.11) -> IKTarget:
    """A hand-made power grasp of a standing 6 cm cylinder: palm facing +x from the robot's side,
    fingers horizontal along -y wrapping around it, thumb up, the palm at `height` (m)."""
    palm = np.eye(4)
    palm[:3, :3] = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], dtype=float)
    palm[:3, 3] = [xy[0] - 0.065, xy[1], height]
    names = ik.hand_joints
    q = dict.fromkeys(names, 0.0)
    for finger in range(3):
        q[str(4 * finger + 1)], q[str(4 * finger + 2)], q[str(4 * finger + 3)] = 0.6, 0.9, 0.6
    q.update({"12": 0.8, "13": 0.0, "14": 0.4, "15": 0.4})
    return hand_target(ik, palm, np.array([q[n] for n in names]))


def test_fingers_of_the_joints(ik):
    fingers = finger_of_joints(ik)
    names = ik.joint_names
    assert (fingers[:7] == -1).all()  # the arm tells no contact
    assert all(fingers[names.index(side)] == -1 for side in ("0", "4", "8"))  # side-to-side joints neither
    assert all(fingers[names.index(j)] == fingers[names.index("1")] for j in ("2", "3"))  # one finger's flexion
    assert len({fingers[names.index(j)] for j in ("1", "5", "9", "12")}) == 4  # index, middle, ring, thumb


def run_in_twin(assembly, ik, xy, object_xy=None, scripted=False, until=30.0, each_cycle=None, conveyor=None,
                follow=False, workspace=Workspace()):
    """The executor on the twin's arm and hand drivers, cycle by cycle, for a side grasp of a cylinder
    standing at `xy` (the cylinder put at `object_xy`, default there too; on a `conveyor`'s tray if one is
    given, and with `follow` the plan kept on it by FollowedPlan from its true position, seen at 5 Hz);
    returns (executor, scene, the cylinder's start height)."""
    from sim_twin.drivers import SimJointDriver
    from sim_twin.scene import TwinScene

    grasp = side_grasp(ik, xy)
    plan_ = plan_grasp(ik, grasp, ik.home, GraspPlanConfig(lift_height=0.10))
    assert all(r.converged for r in plan_.solves.values())
    scene = TwinScene(assembly)
    scene.add_object(named_object("cylinder"), xy if object_xy is None else object_xy, scripted=scripted)
    if conveyor is not None:
        scene.add_conveyor("cylinder", conveyor)
    follower = ObjectFollower(ik) if follow else None
    box = palm_workspace_check(assembly, workspace)
    if follow:
        follower.start(plan_, scene.object_pose("cylinder"))
    arm, hand = SimJointDriver(scene, assembly.arm.config), SimJointDriver(scene, assembly.hand.config)
    arm.connect()
    hand.connect()
    control_dt = 1.0 / 120.0
    steps = round(control_dt / scene.config.timestep)
    tips = assembly.hand.config
    executor = GraspExecutor(plan_, OnlineTrajectory(JointLimits.from_joints(assembly.joints), control_dt, scene.qpos()),
                             7, finger_of_joints(ik), finger_names=tuple(tips.fingertip_links),
                             thumb=tips.thumb_tip, following=follow)
    z0 = scene.object_pose("cylinder")[2, 3]
    executor.start(0.0, z0)
    names, t = assembly.joint_names, 0.0
    while executor.phase not in TERMINAL and t < until:
        if follow:
            if round(t * 120) % 24 == 0:  # a camera frame
                follower.seen(scene.clock.now_ns(), scene.object_pose("cylinder"))
            follower.update(executor, scene.clock.now_ns(), t, box)
        q = executor.update(t, scene.qpos(), scene.object_pose("cylinder")[2, 3])
        arm.command(JointTargets(scene.clock.now_ns(), "base", tuple(names[:7]), q[:7]))
        hand.command(JointTargets(scene.clock.now_ns(), "base", tuple(names[7:]), q[7:]))
        scene.step(steps)
        t += control_dt
        if each_cycle is not None:
            each_cycle(executor, scene)
    assert arm.guard.rejections == {} and hand.guard.rejections == {}
    return executor, scene, z0


def test_a_path_the_guards_would_refuse_is_found_before_execution(assembly, ik):
    """The drivers refuse a palm outside the workspace box, and the table is solid: a plan whose straight legs
    go there is found before execution, and a blocked approach goes via the raised pre-grasp instead."""
    from planner.motion.grasp_execution import blocked_leg, with_clear_path

    plan_ = plan_grasp(ik, side_grasp(ik, (0.5, 0.0)), ik.home, GraspPlanConfig(lift_height=0.10))
    box = palm_workspace_check(assembly, Workspace())
    assert blocked_leg(plan_, ik.joint_names, box) == ""
    near = palm_workspace_check(assembly, Workspace(upper=(0.42, 0.6, 0.8)))  # the grasp pose is at x 0.435
    assert blocked_leg(plan_, ik.joint_names, near).startswith("to the reach (")
    # from home, straight to the pre-grasp (palm at 11 cm), the opening thumb sweeps through the table
    direct = blocked_leg(plan_, ik.joint_names, box, ik.clearance)
    assert direct.startswith("to the pregrasp (") and direct.endswith("mm clearance")
    via, why = with_clear_path(plan_, ik.joint_names, box, ik.clearance)
    assert why == "" and via.approach_via is plan_.retreat
    assert [name for name, _, _ in via.legs()][:3] == ["via", "pregrasp", "reach"]
    assert blocked_leg(via, ik.joint_names, box, ik.clearance) == ""
    never = with_clear_path(plan_, ik.joint_names, lambda configuration: "no")
    assert never[0] is plan_ and never[1].startswith("to the pregrasp (")


def test_twin_grasps_lifts_and_holds_a_cylinder(assembly, ik):
    grasp = side_grasp(ik, (0.5, 0.0))
    assert approach_direction(ik, grasp.palm) == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)
    assert named_object("cylinder").size == (0.03, 0.12)
    executor, scene, z0 = run_in_twin(assembly, ik, (0.5, 0.0))
    phases = [tr.target for tr in executor.transitions]
    assert phases == [Phase.APPROACH, Phase.GRASP, Phase.CLOSE, Phase.LIFT, Phase.HOLD, Phase.DONE], executor.transitions
    assert executor.transitions[-1].time_s - executor.transitions[-2].time_s >= 2.0  # held 2 s before done
    assert "finger(s) blocked" in executor.transitions[-1].reason and "thumb_tip_head" in executor.transitions[-3].reason
    assert executor.outcome.verdict == "lifted" and executor.outcome.reason == executor.transitions[-1].reason
    fresh = executor.new_transitions()
    assert fresh == executor.transitions and executor.new_transitions() == []  # each reported once
    scene.step(240)  # held for another second: not dropped
    assert scene.object_pose("cylinder")[2, 3] - z0 > 0.09


def test_a_close_on_nothing_closes_further_then_gives_up_without_lifting(assembly, ik):
    """The cylinder 20 cm to the side of the grasp: no finger meets anything, so the close steps the fingers
    further, finds no contact and backs away; the object is never touched."""
    executor, scene, z0 = run_in_twin(assembly, ik, (0.5, 0.0), object_xy=(0.5, -0.2))
    assert np.allclose(scene.object_pose("cylinder")[:3, 3], [0.5, -0.2, z0], atol=1e-3)
    phases = [tr.target for tr in executor.transitions]
    assert Phase.LIFT not in phases and phases[-3:] == [Phase.RETREAT, Phase.RETURN, Phase.FAILED], executor.transitions
    assert phases.count(Phase.CLOSE) == 1 + executor.config.max_close_steps
    assert executor.failure == "no_contact" and executor.outcome.verdict == "no_contact"
    assert executor.outcome.reason.startswith("the close found 0 finger(s)")  # why it retreated, not "back at the start"


def test_an_object_taken_out_of_the_hand_is_a_slip(assembly, ik):
    """A kinematic cylinder the hand closes on and lifts; half a second into the hold it is teleported away:
    the fingers close on nothing, and the executor calls it a slip and retreats."""

    def take_away(executor, scene):
        if executor.phase == Phase.HOLD and not hasattr(scene, "taken"):
            scene.taken = True
            away = np.eye(4)
            away[:3, 3] = [0.2, 0.5, 0.06]
            scene.move_object("cylinder", away)

    executor, _, _ = run_in_twin(assembly, ik, (0.5, 0.0), scripted=True, each_cycle=take_away)
    phases = [tr.target for tr in executor.transitions]
    assert Phase.HOLD in phases and phases[-3:] == [Phase.RETREAT, Phase.RETURN, Phase.FAILED], executor.transitions
    assert executor.failure == "slipped" and "slipped during the hold" in executor.transitions[-3].reason


def test_a_palm_blocked_short_of_the_grasp_closes_where_it_is(assembly, ik):
    """The cylinder pinned (kinematic) 3 cm nearer the robot than the grasp expects: the reach stops on it, and
    rather than pushing on until the phase times out the arm stops there and the hand closes (a guarded move)."""
    executor, _, _ = run_in_twin(assembly, ik, (0.5, 0.0), object_xy=(0.47, 0.0), scripted=True, until=6.0)
    reasons = [(tr.source, tr.target, tr.reason) for tr in executor.transitions]
    grasp_at = next(tr.time_s for tr in executor.transitions if tr.target == Phase.GRASP)
    blocked = next(tr for tr in executor.transitions if tr.target == Phase.CLOSE)
    assert blocked.reason.startswith("palm blocked") and blocked.reason.endswith("closing there"), reasons
    assert blocked.time_s - grasp_at > executor.config.blocked_reach_seconds
    arm_short = np.abs(executor.trajectory.target[:7] - executor.plan.reach[:7]).max()
    assert arm_short > executor.config.arm_tolerance  # the arm's target is where it stopped, not the grasp pose


def test_the_object_motion_fits_its_velocity_extrapolates_and_freezes():
    rng = np.random.default_rng(0)
    motion = ObjectMotion()
    v = np.array([0.0, 0.05, 0.0])
    assert motion.velocity() is None and motion.predict(0) is None
    for k in range(10):  # 5 Hz, 1 mm of tracking noise
        motion.add(k * 200_000_000, np.array([0.5, -0.1, 0.06]) + v * 0.2 * k + rng.normal(0, 0.001, 3))
    assert np.linalg.norm(motion.velocity() - v) < 0.005
    expected = np.array([0.5, -0.1, 0.06]) + v * 2.5
    assert np.linalg.norm(motion.predict(2_500_000_000) - expected) < 0.004
    motion.freeze()
    motion.add(2_000_000_000, np.array([9.0, 9.0, 9.0]))  # the hand hides it: what the tracker says is ignored
    assert np.linalg.norm(motion.predict(2_500_000_000) - expected) < 0.004


def test_a_followed_plan_moves_every_palm_with_the_object_and_keeps_its_orientation(ik):
    plan_ = plan_grasp(ik, side_grasp(ik, (0.5, -0.1)), ik.home, GraspPlanConfig(lift_height=0.10))
    followed = FollowedPlan(ik, plan_, np.array([0.5, -0.1, 0.06, 0.0]))
    moved = followed.at(np.array([0.5, 0.05, 0.06, 0.0]))  # 15 cm along the conveyor: linearised anew on the way
    palm = ik.assembly.palm_link
    for name in ("pregrasp", "reach", "closed", "lift", "retreat"):
        before = ik.forward(getattr(plan_, name), [palm])[palm]
        after = ik.forward(getattr(moved, name), [palm])[palm]
        assert np.linalg.norm(after[:3, 3] - before[:3, 3] - [0.0, 0.15, 0.0]) < 0.003, name
        turn = np.degrees(np.arccos(np.clip((np.trace(after[:3, :3] @ before[:3, :3].T) - 1) / 2, -1, 1)))
        assert turn < 1.0, name
    assert np.array_equal(moved.start, plan_.start)  # a failed attempt returns where it began
    assert followed.strayed == {}
    followed.at(np.array([0.5, 0.45, 0.06, 0.0]))  # past the arm's reach for this grasp: said, not silently wrong
    assert "reach" in followed.strayed and followed.strayed["reach"] > 0.005


def test_a_followed_plan_turns_every_palm_about_the_objects_vertical_axis_with_it(ik):
    """The object turned 0.3 rad (17 deg) about the vertical through its position and shifted 2 cm: each
    followed palm turned and carried with it as a rigid body, in small linearised steps."""
    from scipy.spatial.transform import Rotation

    plan_ = plan_grasp(ik, side_grasp(ik, (0.5, -0.1)), ik.home, GraspPlanConfig(lift_height=0.10))
    anchor = np.array([0.5, -0.1, 0.06, 0.0])
    followed = FollowedPlan(ik, plan_, anchor)
    state = np.array([0.51, -0.08, 0.06, 0.3])
    moved = followed.at(state)
    turn = Rotation.from_rotvec([0.0, 0.0, 0.3]).as_matrix()
    palm = ik.assembly.palm_link
    for name in ("pregrasp", "reach", "closed", "lift", "retreat"):
        before = ik.forward(getattr(plan_, name), [palm])[palm]
        after = ik.forward(getattr(moved, name), [palm])[palm]
        expected = turn @ (before[:3, 3] - anchor[:3]) + state[:3]
        assert np.linalg.norm(after[:3, 3] - expected) < 0.003, (name, after[:3, 3], expected)
        off = Rotation.from_matrix(after[:3, :3] @ (turn @ before[:3, :3]).T).magnitude()
        assert np.degrees(off) < 1.0, name
    assert followed.strayed == {}
    rates = followed.rates(np.array([0.0, 0.0, 0.0, 0.5]))  # turning on the spot: the palms sweep round it
    assert all(np.abs(r).max() > 0.05 for n, r in rates.items()), rates


def test_the_follower_counts_the_objects_turn_from_the_first_pose_it_saw_without_jumps(ik):
    follower = ObjectFollower(ik, FollowConfig(follow_turn=True))
    tilt = pose_from_xyz_rpy([0.5, 0.0, 0.06], (np.pi / 2, 0.0, 0.7))  # lying on its side, turned 0.7 rad
    assert follower.planar(tilt)[3] == 0.0  # the first pose seen is the reference
    for k in range(1, 20):  # 20 deg a frame, past a half turn: unwrapped
        turned = pose_from_xyz_rpy([0.5, 0.0, 0.06], (0.0, 0.0, np.radians(20 * k))) @ tilt
        turned[:3, 3] = [0.5, 0.0, 0.06]
        assert abs(follower.planar(turned)[3] - np.radians(20 * k)) < 1e-9
    still = ObjectFollower(ik, FollowConfig(follow_turn=False))
    still.planar(tilt)
    assert still.planar(pose_from_xyz_rpy([0.5, 0.0, 0.06], (0.0, 0.0, 1.0)) @ tilt)[3] == 0.0


def test_a_cylinder_riding_a_conveyor_is_picked_when_the_plan_follows_it_and_missed_when_not(assembly, ik):
    from sim_twin.object_motion import Conveyor

    conveyor = Conveyor(velocity=(0.0, 0.05))
    executor, scene, z0 = run_in_twin(assembly, ik, (0.5, -0.1), conveyor=conveyor, follow=True)
    assert executor.outcome.verdict == "lifted", executor.transitions
    assert scene.object_pose("cylinder")[1, 3] > 0.0  # it was carried 10 cm and more before it left the tray
    assert scene.object_pose("cylinder")[2, 3] - z0 > 0.08
    executor, scene, z0 = run_in_twin(assembly, ik, (0.5, -0.1), conveyor=conveyor, until=20.0)
    assert executor.outcome.verdict != "lifted", executor.transitions  # the plan where the object was: open loop


def test_an_object_carried_out_of_reach_ends_the_attempt_before_a_command_is_refused(assembly, ik):
    from sim_twin.object_motion import Conveyor

    narrow = Workspace(upper=(0.85, -0.05, 0.8))  # the palm may not pass y = -5 cm; the cylinder rides +y
    executor, scene, _ = run_in_twin(assembly, ik, (0.5, -0.1), conveyor=Conveyor(velocity=(0.0, 0.05)), follow=True,
                                     workspace=narrow)
    assert executor.outcome.verdict == "out_of_reach", executor.transitions
    assert "the object moved out of reach" in executor.outcome.reason and "outside the workspace box" in executor.outcome.reason
    # given up in the approach, before the hand reached the object: straight back to the start, the way it came
    assert [(t.source, t.target) for t in executor.transitions][-2:] == [(Phase.APPROACH, Phase.RETURN),
                                                                         (Phase.RETURN, Phase.FAILED)]


def test_a_moving_target_given_its_velocity_is_trailed_far_less_than_one_approached_to_rest(assembly):
    limits = JointLimits.from_joints(assembly.joints)
    start = np.array(assembly.home(), dtype=float)
    velocity = np.zeros(len(start))
    velocity[0] = 0.1  # rad/s, the shoulder following a conveyor
    lag = {}
    for given in (False, True):
        trajectory = OnlineTrajectory(limits, 1.0 / 120.0, start)
        for k in range(1, 361):  # 3 s, re-targeted every cycle
            target = start + velocity * k / 120.0
            trajectory.set_target(target, velocity=velocity if given else None, synchronised=False)
            state = trajectory.step()
            assert (np.abs(state.velocity) <= limits.velocity + 1e-9).all()
        lag[given] = float(target[0] - state.position[0])
    assert lag[False] > 0.002 and abs(lag[True]) < lag[False] / 4, lag
    trajectory.come_to_rest()  # the target stops moving: arrive there at rest
    for _ in range(240):
        state = trajectory.step()
    assert state.finished and np.allclose(state.velocity, 0.0) and np.allclose(state.position, target, atol=1e-6)


def test_a_grasp_the_arm_could_not_follow_where_the_object_is_going_is_not_started(ik):
    plan_ = plan_grasp(ik, side_grasp(ik, (0.5, -0.1)), ik.home, GraspPlanConfig(lift_height=0.10))
    for speed, followable in ((0.05, True), (0.2, False)):  # 15 cm in 3 s: reachable; 60 cm (to y = 0.5): not
        follower = ObjectFollower(ik)
        for k in range(6):
            follower.seen(k * 200_000_000, pose_from_xyz_rpy([0.5, -0.1 + speed * 0.2 * k, 0.06], (0, 0, 0)))
        why = follower.followable(plan_, pose_from_xyz_rpy([0.5, -0.1 + speed, 0.06], (0, 0, 0)))
        assert (why == "") == followable, why
    assert why.startswith("cannot follow the object for 3 s (60 cm): the reach")


def test_the_path_ahead_shows_where_a_stop_overshoots_the_ends_it_runs_between(assembly):
    """A joint moving fast, told to stop where it is: it cannot, and brakes past that point before it comes
    back. Its current position and its target are both at the stop; only the path between them says how far
    it goes, which is what the follower checks against the workspace."""
    limits = JointLimits.from_joints(assembly.joints)
    start = np.array(assembly.home(), dtype=float)
    trajectory = OnlineTrajectory(limits, 1.0 / 120.0, start)
    goal = start.copy()
    goal[0] += 1.0
    trajectory.set_target(goal)
    for _ in range(60):  # half a second: under way, at speed
        state = trajectory.step()
    assert state.velocity[0] > 0.3
    path = trajectory.path_ahead(0.05)
    assert np.allclose(path[-1], goal) and all(np.all(np.abs(q - start) <= 1.0 + 1e-9) for q in path)
    here = state.position.copy()
    trajectory.set_target(here)  # stop here
    trajectory.step()
    path = trajectory.path_ahead(0.05)
    assert np.allclose(path[-1], here, atol=1e-9)
    overshoot = max(q[0] for q in path) - here[0]
    assert overshoot > 0.02, overshoot  # the brake runs on past the stop it is told
    assert all(abs(q[0] - path[0][0]) < 0.2 for q in path)  # and nowhere near where it was going


def test_the_switch_candidates_are_the_palms_within_the_bounds_nearest_first():
    config = FollowConfig(switch_shift=0.02, switch_turn=np.radians(20))
    palm = pose_from_xyz_rpy([0.0, 0.05, 0.02], (0.3, 0.0, 0.0))
    palms = [palm @ pose_from_xyz_rpy(shift, rpy) for shift, rpy in (
        ([0.015, 0.0, 0.0], (0, 0, 0)),  # 15 mm: within, but further than the next
        ([0.0, 0.005, 0.0], (0, 0, np.radians(5))),  # 5 mm and 5 deg: the nearest
        ([0.025, 0.0, 0.0], (0, 0, 0)),  # too far
        ([0.0, 0.0, 0.0], (np.radians(25), 0, 0)),  # turned too far
    )]
    assert switch_candidates(palm, palms, config) == [1, 0]
    assert switch_candidates(palm, palms, FollowConfig(switch_shift=0.01, switch_turn=np.radians(20))) == [1]


def test_a_grasp_switched_during_the_approach_is_the_one_executed_and_only_then(assembly, ik):
    """Half-way to the pre-grasp the plan is switched to the same grasp 1 cm higher, planned from where the arm is:
    the attempt lifts with the new plan's grasp, and a failure would still return to where it started."""
    first = plan_grasp(ik, side_grasp(ik, (0.5, 0.0)), ik.home, GraspPlanConfig(lift_height=0.10))
    switched = {}

    def switch_midway(executor, scene):
        if not switched and executor.phase == Phase.APPROACH and len(executor.transitions) == 1 \
                and np.abs(scene.qpos() - first.start).max() > 0.2:
            plan_ = plan_grasp(ik, side_grasp(ik, (0.5, 0.0), height=0.12), scene.qpos(), GraspPlanConfig(lift_height=0.10))
            assert switch_step(ik, first, plan_, 0.3) == ""
            assert switch_step(ik, first, plan_, 1e-4).startswith("its pregrasp moves joint")
            executor.switch(plan_)
            switched["plan"] = plan_

    executor, scene, z0 = run_in_twin(assembly, ik, (0.5, 0.0), each_cycle=switch_midway)
    assert "plan" in switched and executor.outcome.verdict == "lifted", executor.transitions
    assert np.allclose(executor.plan.reach, switched["plan"].reach)
    assert np.allclose(executor.plan.start, first.start) and not np.allclose(switched["plan"].start, first.start)
    assert scene.object_pose("cylinder")[2, 3] - z0 > 0.08
    with pytest.raises(RuntimeError, match="only during the approach"):
        executor.switch(switched["plan"])
