"""Sanity checks of the grasp success harness that could fail."""

import numpy as np
import pytest

from core.object_set import named_object
from core.robots.description import load_assembly
from sim_twin.harness import DIRECTIONS, Grasp, GraspHarness, HarnessConfig
from tests.helpers import facing_cylinder, FINGERS

@pytest.fixture(scope="module")
def harness():
    return GraspHarness(load_assembly("leap"))


@pytest.fixture(scope="module")
def open_hand(harness):
    return {n: 0.0 for n in harness.joint_names}


@pytest.fixture(scope="module")
def power_grasp(harness, open_hand):
    return harness.close_on_object(Grasp("cylinder", facing_cylinder(gap=0.002), open_hand), FINGERS)


def test_hand_10cm_away_fails(harness, open_hand):
    result = harness.evaluate(Grasp("cylinder", facing_cylinder(gap=0.10), open_hand))
    assert not result.success and not result.protocol_success
    assert result.penetration == 0.0
    assert max(result.displacement.values()) > 0.02


def test_open_hand_palm_a_few_mm_away_fails(harness, open_hand):
    result = harness.evaluate(Grasp("cylinder", facing_cylinder(gap=0.003), open_hand))
    assert not result.success and not result.protocol_success


def test_enveloping_power_grasp_succeeds(harness, power_grasp):
    assert power_grasp.joints["1"] > 0.2 and power_grasp.joints["3"] > 0.5  # the fingers did wrap
    result = harness.evaluate(power_grasp)
    assert result.success and result.protocol_success
    assert set(result.displacement) == set(DIRECTIONS)
    assert max(result.displacement.values()) < 0.02
    assert result.penetration < 0.005


def test_grasp_shifted_into_the_object_is_not_a_success(harness, power_grasp):
    shifted = power_grasp.wrist_pose.copy()
    shifted[:3, 3] += shifted[:3, 0] * 0.03  # 3 cm along the palm normal, into the cylinder
    result = harness.evaluate(Grasp("cylinder", shifted, power_grasp.joints))
    assert result.penetration > 0.02
    assert not result.success


def test_verdicts_are_deterministic(harness, power_grasp):
    a, b = harness.evaluate(power_grasp), harness.evaluate(power_grasp)
    assert a == b


def test_closing_directions_follow_the_geometry(harness, open_hand):
    closing = harness.closing_directions(Grasp("cylinder", facing_cylinder(gap=0.01), open_hand), named_object("cylinder"))
    for name in FINGERS:
        assert closing[harness.joint_names.index(name)] == 1.0, name  # LEAP flexion is positive
    # the same fingers with the object behind the hand: opening brings them closer
    behind = facing_cylinder(gap=0.01)
    behind[:3, 3] += behind[:3, 0] * 0.12  # palm moved past the cylinder: the object is behind it
    closing = harness.closing_directions(Grasp("cylinder", behind, open_hand), named_object("cylinder"))
    assert closing[harness.joint_names.index("3")] == -1.0


def test_bad_grasps_are_refused(harness, open_hand):
    with pytest.raises(ValueError, match="missing"):
        harness.evaluate(Grasp("cylinder", np.eye(4), {"0": 0.0}))
    bad = dict(open_hand, **{"3": float("nan")})
    with pytest.raises(ValueError, match="non-finite"):
        harness.evaluate(Grasp("cylinder", np.eye(4), bad))


def test_drives_are_capped_at_the_effort_limits(harness, open_hand):
    """Trap (1): SAPIEN ignores the URDF's effort; uncapped LEAP drives squeeze with ~180 N m."""
    grasp = Grasp("cylinder", facing_cylinder(gap=0.002), open_hand)
    scene, _, joints, *_ = harness._build_scene(grasp, named_object("cylinder"))  # keep the scene alive
    assert [j.force_limit for j in joints] == pytest.approx([0.95] * 16)
    uncapped = GraspHarness(load_assembly("leap"), HarnessConfig(cap_at_effort_limit=False))
    scene, _, joints, *_ = uncapped._build_scene(grasp, named_object("cylinder"))
    assert min(j.force_limit for j in joints) > 100


def test_the_robust_verdict_perturbs_within_bounds_and_reproducibly(harness, power_grasp):
    from sim_twin.harness import RobustConfig, RobustHarness, RobustResult

    robust = RobustHarness(load_assembly("leap"), config=RobustConfig(trials=4))
    frictions = [h.config.friction for h in robust.harnesses]
    assert all(0.6 <= f <= 1.2 for f in frictions) and len(set(frictions)) == 4
    assert all(250.0 <= h.config.object_density <= 1000.0 and h.config.object_points == 6000 for h in robust.harnesses)
    a = robust.perturbed(power_grasp, np.random.default_rng(3))
    b = robust.perturbed(power_grasp, np.random.default_rng(3))
    assert np.array_equal(a.wrist_pose, b.wrist_pose) and a.joints == b.joints
    shift = np.linalg.norm(a.wrist_pose[:3, 3] - power_grasp.wrist_pose[:3, 3])
    turn = np.degrees(np.arccos(np.clip((np.trace(a.wrist_pose[:3, :3].T @ power_grasp.wrist_pose[:3, :3]) - 1) / 2, -1, 1)))
    assert 0 < shift <= 0.003 and 0 < turn <= 3.0
    moved = np.array([a.joints[n] - power_grasp.joints[n] for n in harness.joint_names])
    assert np.abs(moved).max() <= 0.05 + 1e-12 and np.abs(moved).max() > 0
    # the enveloping power grasp survives each kind of perturbation alone (all of them at once, it drops in
    # some trials: it is marginal); an open hand near the cylinder never holds
    still = dict(wrist_mm=0.0, wrist_deg=0.0, joints_rad=0.0, friction=(3.0, 3.0), mass_scale=(1.0, 1.0))
    for kind in (dict(wrist_mm=3.0), dict(wrist_deg=3.0), dict(joints_rad=0.05), dict(friction=(0.6, 1.2), mass_scale=(0.5, 2))):
        alone = RobustHarness(load_assembly("leap"), config=RobustConfig(trials=2, **{**still, **kind}))
        assert alone.evaluate(power_grasp, 0).robust, kind
    open_near = Grasp("cylinder", facing_cylinder(gap=0.003), {n: 0.0 for n in harness.joint_names})
    assert robust.evaluate(open_near, 1) == RobustResult(False, 0, 4)
