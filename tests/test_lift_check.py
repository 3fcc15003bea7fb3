"""The lift check: a grasp run by the pipeline's executor on the twin, table and gravity included."""

from __future__ import annotations

import numpy as np
import pytest

from core.object_set import named_object
from core.robots.description import load_assembly
from planner.motion.lift_check import LiftCheck
from sim_twin.grasp_world import TwinGraspWorlds
from tests.helpers import bringup


@pytest.fixture(scope="module")
def check():
    assembly = load_assembly("leap", "xarm7")
    return LiftCheck(assembly, TwinGraspWorlds(assembly))


def test_the_bringup_grasp_lifts_the_cylinder(check):
    wrist, joints = bringup()
    result = check(named_object("cylinder"), wrist, joints)
    assert result.success and result.outcome == "lifted" and result.rise > 0.08, result
    assert result.phases[-3:] == ("lift", "hold", "done") and "thumb_tip_head" in result.reason
    assert "thumb_tip_head" in result.lifted_with and len(result.lifted_with) >= 2 and result.pushed < 0.04, result
    assert result.approach_pushed < 0.005 and result.approach_tilt < np.radians(0.2), result  # the approach does not touch it
    assert result.held_with, result


def test_the_lift_check_runs_at_the_xarms_control_rate():
    """The hardware graph's motion node cycles at the xArm's 100 Hz: the world steps its physics a whole number
    of times per cycle, so the drivers' velocity guard sees the cycle the trajectory was planned for (at 240 Hz
    physics a 10 ms cycle rounded to 8.3 ms, and every approach faulted at 1.8 rad/s); a world asked for a
    cycle its physics cannot step says so."""
    from planner.motion.lift_check import LiftCheckConfig

    assembly = load_assembly("leap", "xarm7")
    wrist, joints = bringup()
    worlds = TwinGraspWorlds(assembly, control_hz=100.0)
    result = LiftCheck(assembly, worlds, LiftCheckConfig(control_hz=100.0))(named_object("cylinder"), wrist, joints)
    assert result.success and result.outcome == "lifted" and result.rise > 0.08, result
    world = TwinGraspWorlds(assembly)(named_object("cylinder"), (0.5, 0.0), 0.0)
    with pytest.raises(ValueError, match="not a whole number"):
        world.step(0.01)


def test_a_predicted_hold_counts_only_when_it_was_not_luck():
    """The motion node executes a candidate whose lift held on the completed solid unless the hold was luck: a
    close that shoved the solid, an approach that tipped it, or a lift that began without the thumb (seed 1's
    cylinder_021: held on the solid by two fingers, the true cylinder slipped out and rolled off the table)."""
    from dataclasses import replace

    from planner.nodes.motion import MotionParams, held_by_luck

    assembly = load_assembly("leap", "xarm7")  # its own check: the module's carries the IK's state between tests
    wrist, joints = bringup()
    held = LiftCheck(assembly, TwinGraspWorlds(assembly))(named_object("cylinder"), wrist, joints)
    params, thumb = MotionParams(), "thumb_tip_head"
    assert held.success and thumb in held.lifted_with and held_by_luck(held, params, thumb) == ""
    fingers = replace(held, lifted_with=tuple(f for f in held.lifted_with if f != thumb))
    assert "without the thumb" in held_by_luck(fingers, params, thumb)
    assert held_by_luck(fingers, replace(params, predict_needs_thumb=False), thumb) == ""
    assert "shoving the object 80 mm" in held_by_luck(replace(held, pushed=0.08), params, thumb)
    assert "tipped 3.0 deg" in held_by_luck(replace(held, approach_tilt=np.radians(3.0)), params, thumb)
    assert held_by_luck(replace(fingers, success=False, outcome="slipped"), params, thumb) == ""  # not a hold at all


def test_an_approach_that_runs_into_the_object_is_seen_before_the_close(check):
    wrist, joints = bringup((0.03, 0.0, 0.0))  # the palm's target 3 cm into the cylinder: the hand shoves it on the way in
    result = check(named_object("cylinder"), wrist, joints)
    assert result.approach_pushed > 0.01 and result.approach_tilt > np.radians(0.3), result


def test_a_grasp_beside_the_object_finds_no_contact_and_one_under_the_table_is_unplannable(check):
    wrist, joints = bringup((0.0, -0.20, 0.0))  # the same hand 20 cm to the side: it closes on air
    beside = check(named_object("cylinder"), wrist, joints)
    assert not beside.success and beside.outcome == "no_contact" and "lift" not in beside.phases, beside
    assert beside.lifted_with == () and beside.pushed < 0.005, beside  # it closed on air: nothing moved
    wrist, joints = bringup((0.0, 0.0, -0.12))  # the palm 7 cm below the table top
    under = check(named_object("cylinder"), wrist, joints)
    assert not under.success and under.outcome == "unplannable" and under.phases == (), under


def visible_cylinder_points(centre_xy, camera, count=1500, seed=0):
    """The cylinder's surface points a camera at `camera` sees (outward normal towards it), base frame."""
    from core.objects import surface_points

    points, normals = surface_points(named_object("cylinder"), 6000, seed=seed)
    points = points + [centre_xy[0], centre_xy[1], named_object("cylinder").half_height()]
    seen = np.einsum("ij,ij->i", normals, camera - points) > 0
    return points[seen][:count]


def test_the_view_hull_completes_a_cylinder_seen_from_one_side():
    from perception.shape_completion import view_hull

    camera = np.array([0.95, 0.0, 0.65])
    points = visible_cylinder_points((0.5, 0.0), camera)
    assert points[:, 0].max() < 0.5 + 0.03 + 1e-6 and points[:, 0].min() > 0.5 - 0.03  # the near side and the top
    vertices, triangles = view_hull(points, camera)
    assert vertices[:, 2].min() == pytest.approx(0.0) and vertices[:, 2].max() == pytest.approx(0.12, abs=1e-3)
    assert np.ptp(vertices[:, :2], axis=0) == pytest.approx([0.06, 0.06], abs=0.008)  # the hidden back is filled
    signed = np.einsum("fi,fi->f", np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                                           vertices[triangles[:, 2]] - vertices[triangles[:, 0]]), vertices[triangles[:, 0]])
    assert signed.sum() / 6 == pytest.approx(np.pi * 0.03**2 * 0.12, rel=0.15)  # outward winding: positive volume
    side = points[points[:, 2] < 0.11]  # the near side alone (a camera level with the top): no depth seen
    assert np.ptp(side[:, 0]) < 0.031
    assert np.ptp(view_hull(side, camera)[0][:, :2], axis=0) == pytest.approx([0.06, 0.06], abs=0.008)
    with pytest.raises(ValueError, match="straight above"):
        view_hull(points, np.array([0.5, 0.0, 1.0]) + [points.mean(0)[0] - 0.5, points.mean(0)[1], 0])


def test_a_floating_view_is_completed_by_its_mirror_image_only():
    from perception.shape_completion import completed_points

    camera = np.array([0.95, 0.0, 0.65])
    points = visible_cylinder_points((0.5, 0.0), camera)
    solid = completed_points(points, camera, table_z=None)
    assert len(solid) == 2 * len(points) and solid[:, 2].min() == pytest.approx(points[:, 2].min())  # nothing dropped
    assert np.ptp(solid[:, 0]) == pytest.approx(0.06, abs=0.008)  # the hidden back half is there
    assert len(completed_points(points, camera)) == 4 * len(points)  # on a table: both dropped onto it too


def test_an_h_lying_down_is_completed_as_two_convex_parts_and_a_cylinder_as_one(tmp_path):
    """The one hull of an H lying on the table (two 10 cm arms, a thin crossbar) fills the notches between
    its arms; the two parts leave most of them out, and the twin builds the object from exactly those
    parts. (The H is mirror-symmetric across the line of sight, as the completion assumes.)"""
    import sapien
    from scipy.spatial import ConvexHull

    from core.objects import ObjectShape, mesh_pieces, triangle_mesh, write_obj_pieces
    from perception.shape_completion import view_hull, view_parts
    from sim_twin.objects import build_object

    camera = np.array([0.95, 0.0, 0.65])
    rng = np.random.default_rng(0)
    arms = [rng.uniform([0.45, y0, 0.0], [0.55, y0 + 0.03, 0.03], size=(500, 3)) for y0 in (0.04, -0.07)]
    bar = rng.uniform([0.49, -0.04, 0.0], [0.51, 0.04, 0.03], size=(150, 3))
    points = np.concatenate([*arms, bar])
    parts = view_parts(points, camera)
    assert len(parts) == 2
    volume = sum(ConvexHull(v).volume for v, _ in parts)
    assert volume < 0.85 * ConvexHull(view_hull(points, camera)[0]).volume  # the notches are left out
    assert len(view_parts(visible_cylinder_points((0.5, 0.0), camera), camera)) == 1
    path = write_obj_pieces(tmp_path / "parts.obj", parts)
    pieces = mesh_pieces(*triangle_mesh(ObjectShape("l", "mesh", mesh_path=str(path))))
    assert len(pieces) == 2 and sum(len(v) for v, _ in pieces) == sum(len(v) for v, _ in parts)
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    body = build_object(scene, ObjectShape("l", "mesh", mesh_path=str(path), convex_parts=True), sapien.Pose())
    shapes = body.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).get_collision_shapes()
    assert len(shapes) == 2


def test_a_ball_is_recognised_from_its_visible_cap_and_a_cylinder_is_not():
    from core.objects import ObjectShape, surface_points
    from perception.shape_completion import resting_sphere

    camera = np.array([0.95, 0.0, 0.65])
    points, normals = surface_points(ObjectShape("ball", "sphere", size=(0.04,)), 4000, seed=1)
    points = points + [0.5, 0.1, 0.04]
    seen = points[np.einsum("ij,ij->i", normals, camera - points) > 0]
    noisy = seen + np.random.default_rng(0).normal(scale=0.0005, size=seen.shape)
    centre, radius = resting_sphere(noisy)
    assert centre == pytest.approx([0.5, 0.1, 0.04], abs=0.002) and radius == pytest.approx(0.04, abs=0.002)
    assert resting_sphere(noisy + [0.0, 0.0, 0.03]) is None  # the same cap floating 3 cm up rests on nothing
    assert resting_sphere(visible_cylinder_points((0.5, 0.0), camera)) is None


def test_a_lift_predicted_on_the_view_hull_follows_the_grasp(check):
    """The bringup grasp, simulated on the solid completed from the cylinder's visible points, holds; the same
    hand 20 cm to the side closes on air: the prediction says so before any arm moves."""
    from perception.shape_completion import view_hull
    from planner.motion.lift_check import LiftCheckConfig, LiftPrediction

    camera = np.array([0.95, 0.0, 0.65])
    predictor = LiftPrediction(check.assembly, check.worlds, LiftCheckConfig())
    with pytest.raises(ValueError, match="set_object"):
        predictor(np.eye(4), {})
    predictor.set_object(*view_hull(visible_cylinder_points((0.5, 0.0), camera), camera))
    on_table = np.eye(4)
    on_table[:3, 3] = [0.5, 0.0, named_object("cylinder").half_height()]
    wrist, joints = bringup()
    held = predictor(on_table @ wrist, joints)
    assert held.success and held.outcome == "lifted", held
    # the plan the arm would run, handed over as it is: run from its own start (here a raised arm)
    from planner.motion.config import GraspPlanConfig
    from planner.motion.grasp_execution import plan_grasp

    start = check.ik.home.copy()
    start[1] -= 0.3
    plan = plan_grasp(check.ik, check.palm_target(on_table, wrist, joints), start, GraspPlanConfig())
    by_plan = predictor(on_table @ wrist, joints, plan)
    assert by_plan.success and by_plan.phases[0] == "approach", by_plan
    wrist, joints = bringup((0.0, -0.20, 0.0))
    assert predictor(on_table @ wrist, joints).outcome == "no_contact"


def test_the_hand_clears_the_object_on_the_bringup_approach_and_not_on_one_through_it(check):
    """HandObjectClearance: the open hand's distance to the cylinder's surface along the legs to the pre-grasp -
    clear on the bringup grasp's approach, negative for the same approach aimed 4 cm into the object."""
    from core.objects import surface_points
    from core.robots.hand_model import HandModel
    from planner.motion.grasp_execution import plan_grasp
    from planner.motion.object_clearance import HandObjectClearance

    cylinder = named_object("cylinder")
    object_pose = np.eye(4)
    object_pose[:3, 3] = [0.5, 0.0, cylinder.half_height()]
    points = surface_points(cylinder, 2000, seed=0)[0] + object_pose[:3, 3]
    clearance = HandObjectClearance(check.ik, HandModel(load_assembly("leap")))

    def approach_gap(offset):
        wrist, joints = bringup(offset)
        plan = plan_grasp(check.ik, check.palm_target(object_pose, wrist, joints), check.ik.home, check.config.plan)
        return clearance.approach(plan, points)

    assert approach_gap((0.0, 0.0, 0.0)) > 0.001
    assert approach_gap((0.0, 0.0, 0.0)) > approach_gap((0.04, 0.0, 0.0))
    far = clearance.at(check.ik.home[None], points + [5.0, 0.0, 0.0])
    assert far.shape == (1,) and far[0] > 3.0  # the hand at home, the object 5 m away


def test_a_hand_that_starts_just_above_a_standing_object_rises_before_it_moves_on(check):
    """Home hangs the fingers 14 cm over the table's near edge: the cylinder (12 cm) standing under them is 2 cm
    below the hand. Any way on from there - straight or via the raised pre-grasp - sweeps the hand across its
    top and knocks it over before the close; rising first (via_departure: palm straight up, then via the
    raised pre-grasp) clears it, and the same grasp lifts it."""
    from core.objects import surface_points
    from core.robots.hand_model import HandModel
    from core.safety import SafetyConfig, palm_workspace_check
    from planner.motion.grasp_execution import departure, plan_grasp, via_departure, via_raised_pregrasp
    from planner.motion.object_clearance import HandObjectClearance
    from planner.nodes.motion import MotionParams

    ik, cylinder, xy = check.ik, named_object("cylinder"), (0.43, -0.04)
    object_pose = np.eye(4)
    object_pose[:3, 3] = [*xy, cylinder.half_height()]
    points = surface_points(cylinder, 2000, seed=0)[0] + object_pose[:3, 3]
    clearance = HandObjectClearance(ik, HandModel(load_assembly("leap")))
    wrist, joints = bringup()
    plan = plan_grasp(ik, check.palm_target(object_pose, wrist, joints), ik.home, check.config.plan)
    assert clearance.at(plan.start[None], points)[0] < MotionParams().predict_depart_clearance
    box = palm_workspace_check(check.assembly, SafetyConfig().workspace)
    via = via_raised_pregrasp(plan, ik.joint_names, box, ik.clearance)
    departing = via_departure(plan, departure(ik, plan.start, check.config.plan), ik.joint_names, box, ik.clearance)
    assert [name for name, _, _ in departing.legs()][:4] == ["depart", "via", "pregrasp", "reach"]
    palm = ik.assembly.palm_link
    up = ik.forward(departing.depart, [palm])[palm] @ np.linalg.inv(ik.forward(plan.start, [palm])[palm])
    assert np.allclose(up[:3, :3], np.eye(3), atol=1e-2) and up[:3, 3] == pytest.approx([0, 0, check.config.plan.depart_height], abs=2e-3)
    assert clearance.approach(departing, points) > 0.03 > 0.0 > clearance.approach(via, points)
    knocked = check(cylinder, wrist, joints, place_xy=xy, yaws=(0.0,), plan=via)
    assert not knocked.success and knocked.approach_tilt > np.radians(45), knocked
    lifted = check(cylinder, wrist, joints, place_xy=xy, yaws=(0.0,), plan=departing)
    assert lifted.success and lifted.approach_pushed < 0.002 and lifted.phases[:4] == ("approach",) * 3 + ("grasp",), lifted
