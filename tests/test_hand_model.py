import numpy as np
import pytest
import torch

from core.pointcloud import bps_encode, normalize_to_unit_ball
from core.robots.description import load_assembly
from core.robots.geometry import collision_primitives, primitive_sdf
from core.robots.hand_model import HandModel, HandModelConfig
from core.robots.kinematics import pose_matrix


@pytest.fixture(scope="module", params=["leap", "allegro"])
def hand(request):
    return HandModel(load_assembly(request.param), dtype=torch.float64)


def _random_poses(hand, batch, seed):
    g = torch.Generator().manual_seed(seed)
    q = hand.kinematics.random_joints(batch, g)
    wrist = pose_matrix(torch.randn(batch, 3, generator=g, dtype=torch.float64) * 0.1,
                        torch.randn(batch, 3, generator=g, dtype=torch.float64))
    return hand.link_poses(q, wrist)


def test_link_clouds_lie_on_their_links_union_surface(hand):
    prims = collision_primitives(hand.kinematics.assembly)
    assert hand.link_points.shape == (len(hand.link_names), 128, 3)
    for i, name in enumerate(hand.link_names):
        d = torch.stack([primitive_sdf(hand.link_points[i], p) for p in prims[name]]).amin(0)
        assert d.abs().max() < 2e-5, name


def test_link_clouds_are_deterministic_per_seed():
    a = HandModel(load_assembly("leap"), HandModelConfig(seed=7))
    b = HandModel(load_assembly("leap"), HandModelConfig(seed=7))
    c = HandModel(load_assembly("leap"), HandModelConfig(seed=8))
    assert torch.equal(a.link_points, b.link_points) and torch.equal(a.link_features, b.link_features)
    assert not torch.equal(a.link_points, c.link_points)


def test_sampling_is_uniform_over_area():
    """On one box, the share of points per face follows face area."""
    hand = HandModel(load_assembly("leap"), HandModelConfig(points_per_link=4000), dtype=torch.float64)
    i = hand.link_names.index("pip")  # a single box of 33 x 29 x 22.7 mm
    normals = hand.link_normals[i]
    size = np.array([0.0330, 0.0290, 0.0227])
    expected = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    expected /= expected.sum()
    observed = normals.abs().argmax(1).bincount(minlength=3).double() / len(normals)
    assert np.allclose(observed.numpy(), expected, atol=0.03)


def test_signed_distance_sign_value_and_gradient(hand):
    poses = _random_poses(hand, 3, seed=0)
    surface = hand.surface_points(poses)
    assert surface.shape == (3, len(hand.link_names) * 128, 3)
    d_surface = hand.signed_distance(surface, poses)
    assert d_surface.max() < 2e-5  # on or (where links nest) inside the hand
    palm = hand.link_names.index(hand.kinematics.assembly.palm_link)
    local_centre = hand.link_points[palm].mean(0)  # inside: the palm's primitives are convex and overlap
    centre = (poses[:, palm, :3, :3] @ local_centre + poses[:, palm, :3, 3])[:, None]
    assert (hand.signed_distance(centre, poses) < 0).all()
    far = centre + torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    d_far = hand.signed_distance(far, poses)
    assert (d_far > 0.8).all() and (d_far < 1.0).all()
    x = (centre + 0.05 * torch.randn(3, 200, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))).requires_grad_()
    d = hand.signed_distance(x, poses)
    (grad,) = torch.autograd.grad(d.sum(), x)
    eps = 1e-6
    fd = torch.stack(
        [(hand.signed_distance(x + eps * e, poses) - hand.signed_distance(x - eps * e, poses)) / (2 * eps)
         for e in torch.eye(3, dtype=torch.float64)], dim=-1)
    assert torch.isfinite(grad).all()
    assert (grad - fd).abs().max() < 1e-4
    assert torch.allclose(grad.norm(dim=-1)[d > 1e-4], torch.ones(1, dtype=torch.float64), atol=1e-6)


def test_signed_distance_to_some_links_only(hand):
    """The distance to a subset of the links is the nearest of those links' own distances; the whole hand's is
    the nearest over all; no link counted: +inf (nothing to be inside)."""
    poses = _random_poses(hand, 2, seed=4)
    x = poses[:, :1, :3, 3] + 0.06 * torch.randn(2, 300, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    links = torch.eye(len(hand.link_names), dtype=torch.bool)
    each = torch.stack([hand.signed_distance(x, poses, links[k]) for k in range(len(links))])  # (L, B, N)
    assert torch.allclose(each.amin(0), hand.signed_distance(x, poses))
    tips = torch.tensor(["tip" in name for name in hand.link_names])
    assert torch.allclose(hand.signed_distance(x, poses, ~tips), each[~tips].amin(0))
    assert (hand.signed_distance(x, poses, tips) != hand.signed_distance(x, poses, ~tips)).any()
    assert torch.isinf(hand.signed_distance(x, poses, torch.zeros(len(links), dtype=torch.bool))).all()


def test_contact_candidates_on_palmar_surfaces(hand):
    contact = hand.kinematics.assembly.hand.config.contact
    assert hand.contact_points.shape == (len(contact.links) * contact.points_per_link, 3)
    poses = _random_poses(hand, 2, seed=3)
    pts = hand.contact_candidates(poses)
    assert hand.signed_distance(pts, poses).max() < 2e-5
    # each candidate sits on a surface patch facing the link's configured palmar direction
    prims = collision_primitives(hand.kinematics.assembly)
    for k, name in enumerate(contact.links):
        local = hand.contact_points[k * contact.points_per_link:(k + 1) * contact.points_per_link]
        direction = torch.tensor(contact.links[name], dtype=torch.float64)
        step = local + 2e-3 * direction
        d_out = torch.stack([primitive_sdf(step, p) for p in prims[name]]).amin(0)
        assert (d_out > 0).float().mean() > 0.8, name


def test_bps_link_features(hand):
    assert hand.link_features.shape == (len(hand.link_names), 124 + 4)
    assert (hand.link_features[:, :124] >= 0).all()
    unit, _, _ = normalize_to_unit_ball(hand.link_points)
    assert unit.norm(dim=-1).max() <= 1 + 1e-9
    perm = torch.randperm(unit.shape[1])
    assert torch.allclose(bps_encode(unit[:, perm], hand.bps_basis), hand.link_features[:, :124])
    # different links have different shapes, hence different features
    assert torch.cdist(hand.link_features[:, :124], hand.link_features[:, :124]).fill_diagonal_(1).min() > 0
