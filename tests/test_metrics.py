import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from core.robots.description import load_assembly
from core.robots.geometry import collision_primitives
from core.robots.hand_model import HandModel
from planner.metrics import (
    contact_wrenches,
    evaluate_quality,
    fibonacci_directions,
    grasp_contacts,
    joint_std,
    max_penetration,
    occupancy_deltas,
    q1_epsilon,
    q1_valid,
    summarize_quality,
)


R = 0.05  # a 10 cm sphere: object-sized, so torque is the limiting side of Q1


def _inward(points):
    return -points / np.linalg.norm(points, axis=1, keepdims=True)


def _tetrahedron():
    p = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3) * R
    return p, _inward(p)


# --- Q1 -----------------------------------------------------------------------------


def test_spread_contacts_are_force_closure():
    assert q1_epsilon(*_tetrahedron()) > 0


def test_one_sided_contacts_have_no_force_closure():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(8, 3))
    d[:, 2] = np.abs(d[:, 2]) + 3.0  # a cap around the north pole
    p = d / np.linalg.norm(d, axis=1, keepdims=True) * R
    assert q1_epsilon(p, np.tile([0.0, 0.0, -1.0], (8, 1))) == 0.0  # every force pushes down
    assert q1_epsilon(p, _inward(p)) == 0.0  # nothing pulls the sphere back up either


def test_too_few_or_bad_contacts_give_zero():
    p, n = _tetrahedron()
    assert q1_epsilon(np.zeros((0, 3)), np.zeros((0, 3))) == 0.0
    assert q1_epsilon(p[:1], n[:1]) == 0.0
    bad = p.copy()
    bad[0, 0] = np.nan
    assert q1_epsilon(bad, n) == 0.0
    with pytest.raises(ValueError):
        q1_epsilon(p, n[:3])


def test_q1_grows_with_friction():
    p, n = _tetrahedron()
    values = [q1_epsilon(p, n, friction=mu) for mu in (0.25, 0.5, 1.0, 2.0)]
    assert np.all(np.diff(values) > 0)
    # Frictionless forces along normals through the centre exert no torque at all.
    assert q1_epsilon(p, n, friction=0.0) == 0.0


def test_q1_torque_scale_bounds():
    """Scaling the torque axes by k >= 1 maps the hull by A = diag(1, 1, 1, k, k, k), so
    eps <= eps(A H) <= k eps; on an object-sized sphere the torque side binds: strict."""
    p, n = _tetrahedron()
    q10, q20 = q1_epsilon(p, n, torque_scale=10.0), q1_epsilon(p, n, torque_scale=20.0)
    assert q10 < q20 <= 2 * q10 + 1e-12
    assert q1_epsilon(p, n, torque_scale=1.0) < q10
    assert q1_epsilon(p, n, torque_scale=0.0) == 0.0  # no torque can be resisted


@pytest.mark.parametrize("friction", [0.5, 1.0, 3.0])
def test_antipodal_point_contacts_cannot_resist_torque_about_their_axis(friction):
    """Both forces act at points on the axis, so every wrench has zero torque about it:
    the wrench set spans 5 of 6 dimensions and no 6-D ball fits, whatever the friction."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    p = np.stack([axis, -axis]) * R
    w = contact_wrenches(p, _inward(p), friction=friction)
    assert np.allclose(w[:, 3:] @ axis, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(w) == 5
    assert q1_epsilon(p, _inward(p), friction=friction) == 0.0
    # A third contact off the axis supplies that torque through friction.
    third = np.cross(axis, [0.0, 0.0, 1.0])
    p3 = np.vstack([p, third / np.linalg.norm(third) * R])
    assert q1_epsilon(p3, _inward(p3), friction=friction) > 0


def test_q1_is_invariant_to_contact_order_and_a_global_normal_flip():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(6, 3))
    p = d / np.linalg.norm(d, axis=1, keepdims=True) * R
    n = _inward(p)
    base = q1_epsilon(p, n)
    assert base > 0
    for _ in range(3):
        perm = rng.permutation(6)
        assert q1_epsilon(p[perm], n[perm]) == pytest.approx(base, rel=1e-9)
    assert q1_epsilon(p, -n) == pytest.approx(base, rel=1e-9)  # -W has the same inscribed ball


def test_q1_valid_zeroes_penetrating_grasps():
    assert q1_valid(0.3, 0.004) == 0.3
    assert q1_valid(0.3, 0.005) == 0.0  # strictly below 5 mm counts
    assert q1_valid(0.3, 0.02) == 0.0
    assert q1_valid(0.3, 0.02, max_penetration=0.03) == 0.3


def test_summary_ratios():
    rng = np.random.default_rng(2)
    q1 = np.where(rng.uniform(size=50) < 0.6, rng.uniform(size=50), 0.0)
    pen = rng.uniform(0.0, 0.01, size=50)
    success = rng.uniform(size=50) < 0.3
    s = summarize_quality(q1, pen, success)
    ok = pen < 0.005
    assert s.mean_q1 == pytest.approx(np.sum(q1[ok]) / 50)
    assert s.non_penetration_ratio == pytest.approx(ok.sum() / 50)
    assert s.torque_balance_ratio == pytest.approx((q1 > 0).sum() / 50)  # raw Q1, penetrating or not
    assert s.success_rate == pytest.approx(success.sum() / 50)
    assert s.mean_penetration == pytest.approx(pen.mean())
    assert summarize_quality(q1, pen).success_rate is None


# --- hand-model metrics --------------------------------------------------------------


@pytest.fixture(scope="module")
def hand():
    return HandModel(load_assembly("leap"), dtype=torch.float64)


@pytest.fixture(scope="module")
def grasp(hand):
    q = hand.kinematics.random_joints(1, torch.Generator().manual_seed(3))[0].numpy()
    return q, np.eye(4)


def _far(wrist):
    out = wrist.copy()
    out[:3, 3] += (1.0, 0.0, 0.0)
    return out


def _box_centre(hand, q, wrist, link="pip"):
    """World position of `link`'s first box centre, and the box's half thickness."""
    box = next(p for p in collision_primitives(hand.kinematics.assembly)[link] if p.kind == "box")
    poses = hand.link_poses(torch.as_tensor(q)[None], torch.as_tensor(wrist)[None])[0].numpy()
    centre = poses[hand.link_names.index(link)] @ box.origin
    return centre[:3, 3], min(box.size) / 2


def _offset_cloud(hand, q, wrist, offset=0.003):
    """An 'object' hugging the hand: its surface samples pushed `offset` outwards, the
    object's outward normals facing the hand."""
    poses = hand.link_poses(torch.as_tensor(q)[None], torch.as_tensor(wrist)[None])
    pts = hand.surface_points(poses)[0].numpy()
    nrm = torch.einsum("lij,lnj->lni", poses[0, :, :3, :3], hand.link_normals).reshape(-1, 3).numpy()
    return pts + offset * nrm, -nrm


def test_penetration_zero_far_and_positive_at_a_box_centre(hand, grasp):
    q, wrist = grasp
    centre, half = _box_centre(hand, q, wrist)
    rng = np.random.default_rng(4)
    cloud = np.vstack([centre + (0.3, 0.0, 0.0) + 0.01 * rng.normal(size=(50, 3)), centre])
    assert max_penetration(hand, q, _far(wrist), cloud) == 0.0
    assert max_penetration(hand, q, wrist, cloud[:-1]) == 0.0  # the cloud 30 cm away
    assert max_penetration(hand, q, wrist, cloud) >= half - 1e-9


def test_contacts_one_per_link(hand, grasp):
    q, wrist = grasp
    pts, nrm = _offset_cloud(hand, q, wrist)
    c, n, links = grasp_contacts(hand, q, wrist, pts, nrm, return_links=True)
    # Every link hugs the cloud (128 samples each), yet each yields exactly one contact.
    assert np.array_equal(links, np.arange(len(hand.link_names)))
    assert c.shape == n.shape == (len(hand.link_names), 3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    poses = hand.link_poses(torch.as_tensor(q)[None], torch.as_tensor(wrist)[None])
    d = hand.signed_distance(torch.as_tensor(c)[None], poses)[0].numpy()
    assert (d < 0.01).all()  # the contacts lie within the threshold of the hand
    for i, p in enumerate(c):  # normals: the object's outward normal there, flipped
        j = np.flatnonzero((pts == p).all(1))
        assert np.allclose(n[i], -nrm[j[0]])


BALL = 0.01  # radius, m


def _ball_near_fingertip(hand, q, wrist):
    """A closed 2 cm ball (surface samples, outward normals) 4 mm off the index fingertip."""
    link = hand.link_names.index("fingertip")
    poses = hand.link_poses(torch.as_tensor(q)[None], torch.as_tensor(wrist)[None])[0]
    p = (poses[link, :3, :3] @ hand.link_points[link, 0] + poses[link, :3, 3]).numpy()
    m = (poses[link, :3, :3] @ hand.link_normals[link, 0]).numpy()
    centre = p + m * (0.004 + BALL)
    d = fibonacci_directions(2000)
    return centre, centre + BALL * d, d, link


def test_contacts_only_on_links_near_a_small_object_and_none_far(hand, grasp):
    q, wrist = grasp
    centre, pts, nrm, link = _ball_near_fingertip(hand, q, wrist)
    c, n, links = grasp_contacts(hand, q, wrist, pts, nrm, return_links=True)
    assert link in links and len(links) < len(hand.link_names)
    assert len(np.unique(links)) == len(links)
    assert (np.einsum("ij,ij->i", n, centre - c) > 0).all()  # pushing into the ball
    c_far, n_far = grasp_contacts(hand, q, _far(wrist), pts, nrm)
    assert c_far.shape == n_far.shape == (0, 3)


def test_evaluate_quality_matches_single_grasp_metrics(hand, grasp):
    q, wrist = grasp
    centre, pts, nrm, _ = _ball_near_fingertip(hand, q, wrist)
    # The ball's centre as one more object point: a hand link around it penetrates.
    pts, nrm = np.vstack([pts, centre]), np.vstack([nrm, [0.0, 0.0, 1.0]])
    box, half = _box_centre(hand, q, wrist)
    inside = wrist.copy()
    inside[:3, 3] += centre - box  # the pip box centre onto the ball centre
    joints, wrists = np.stack([q, q, q]), np.stack([wrist, _far(wrist), inside])
    res = evaluate_quality(hand, joints, wrists, pts, nrm, success=[True, False, True])
    for i in range(3):
        assert res.q1[i] == pytest.approx(q1_epsilon(*grasp_contacts(hand, joints[i], wrists[i], pts, nrm)))
        assert res.penetration[i] == pytest.approx(max_penetration(hand, joints[i], wrists[i], pts))
    assert res.penetration[1] == 0.0 and res.q1[1] == 0.0  # far: no contacts, no penetration
    assert res.penetration[2] >= half - 1e-9 and res.valid_q1[2] == 0.0
    assert np.array_equal(res.valid_q1, np.where(res.penetration < 0.005, res.q1, 0.0))
    assert res.non_penetration_ratio == pytest.approx(np.mean(res.penetration < 0.005))
    assert res.non_penetration_ratio <= 2 / 3 and res.success_rate == pytest.approx(2 / 3)
    assert res.torque_balance_ratio == pytest.approx(np.mean(res.q1 > 0))


# --- diversity -----------------------------------------------------------------------


def test_joint_std():
    rng = np.random.default_rng(5)
    q = rng.uniform(-1, 1, size=16)
    assert joint_std(np.tile(q, (10, 1))) == 0.0
    noise = rng.normal(size=(200, 16))
    spreads = [joint_std(q + s * noise) for s in (0.01, 0.1, 0.5)]
    assert np.all(np.diff(spreads) > 0)
    assert spreads[1] == pytest.approx(0.1, rel=0.1)  # per-joint std of N(0, 0.1^2)


@pytest.fixture(scope="module")
def limits(hand):
    return np.stack([hand.kinematics.lower.numpy(), hand.kinematics.upper.numpy()], axis=1)


def test_occupancy_minimal_for_identical_grasps(limits):
    rng = np.random.default_rng(6)
    t, rot = rng.normal(size=3), Rotation.random(random_state=7).as_matrix()
    q = rng.uniform(limits[:, 0], limits[:, 1])
    for g in (1, 20):
        d = occupancy_deltas(np.tile(t, (g, 1)), np.tile(rot, (g, 1, 1)), np.tile(q, (g, 1)), joint_limits=limits)
        assert d == pytest.approx({"delta_t": 1 / 16, "delta_r": 1 / 16, "delta_q": 1 / 16})  # DDG's 6.25 %


def test_occupancy_large_for_spread_grasps(limits):
    rng = np.random.default_rng(8)
    g = 400
    d = rng.normal(size=(g, 3))
    t = 0.1 * d / np.linalg.norm(d, axis=1, keepdims=True)
    rotvec = Rotation.random(g, random_state=9).as_rotvec()  # axis-angle input
    q = rng.uniform(limits[:, 0], limits[:, 1], size=(g, len(limits)))
    spread = occupancy_deltas(t, rotvec, q, joint_limits=limits)
    assert min(spread.values()) > 0.9
    few = occupancy_deltas(t[:4], rotvec[:4], q[:4], joint_limits=limits)
    assert max(few.values()) <= 4 / 16 < spread["delta_t"]


def test_occupancy_bins_follow_the_definition():
    # One grasp along each Fibonacci direction fills every translation bin.
    d = fibonacci_directions(16)
    g = len(d)
    out = occupancy_deltas(0.2 * d, np.tile(np.eye(3), (g, 1, 1)), np.zeros((g, 2)))
    assert out["delta_t"] == 1.0
    # Rolls at the 16 bin centres fill one Euler angle; the other two stay in one bin.
    roll = -np.pi + (np.arange(16) + 0.5) * 2 * np.pi / 16
    rot = Rotation.from_euler("xyz", np.stack([roll, np.zeros(16), np.zeros(16)], 1)).as_matrix()
    out = occupancy_deltas(0.2 * d, rot, np.zeros((g, 2)))
    assert out["delta_r"] == pytest.approx((16 + 1 + 1) / (3 * 16))
    # Joints: each joint's own range is cut, and the proportions are averaged over joints.
    q = np.stack([np.linspace(0.0, 1.0, 16), np.full(16, 0.5)], 1)
    out = occupancy_deltas(0.2 * d, rot, q, joint_limits=[[0.0, 1.0], [0.0, 1.0]])
    assert out["delta_q"] == pytest.approx((16 + 1) / 32)


def test_evaluate_quality_forwards_q1_parameters(hand, grasp):
    q, wrist = grasp
    pts, nrm = _offset_cloud(hand, q, wrist)  # one contact on each of the 17 links, all around
    contacts = grasp_contacts(hand, q, wrist, pts, nrm)
    res = evaluate_quality(hand, np.stack([q, q]), np.stack([wrist, _far(wrist)]), pts, nrm,
                           friction=0.5, torque_scale=5.0)
    assert res.q1[0] == pytest.approx(q1_epsilon(*contacts, friction=0.5, torque_scale=5.0))
    assert 0 < res.q1[0] < q1_epsilon(*contacts)  # lower than at DGTR's mu 1, scale 10
    assert res.torque_balance_ratio == 0.5
