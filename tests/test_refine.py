"""AB-TTA refinement: a grasp pushed into the object comes back out without letting go of it."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from core.object_set import named_object
from core.objects import surface_points
from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from planner.grasp_models.config import ABTTAConfig
from planner.grasp_models.refine import ABTTA
from planner.metrics import max_penetration
from sim_twin.harness import Grasp, GraspHarness


def bringup_grasp(hand: HandModel) -> tuple[torch.Tensor, torch.Tensor]:
    """The LEAP config's hand-made cylinder grasp as (wrist pose, joints)."""
    config = hand.kinematics.assembly.hand.config
    grasp = config.bringup_grasp
    q = torch.tensor([grasp.joints.get(n, h) for n, h in zip(config.joint_names, config.home_vector())])
    palm = np.eye(4)
    palm[:3, :3] = Rotation.from_euler("xyz", grasp.palm_rpy).as_matrix()
    palm[:3, 3] = grasp.palm_xyz
    links = hand.kinematics.forward(q[None])[0].double().numpy()
    wrist = palm @ np.linalg.inv(links[hand.kinematics.link_names.index(config.tip_link)])
    return torch.as_tensor(wrist, dtype=torch.float32)[None], q[None]


def contacts(refiner: ABTTA, wrist, joints, cloud) -> int:
    poses = refiner.hand.link_poses(joints, wrist)
    return int((torch.cdist(refiner.hand.contact_candidates(poses), cloud[None]).amin(-1) < 0.01).sum())


def squeezed_cylinder_grasp(hand: HandModel):
    """The bringup grasp with its fingers driven ~1 cm into the cylinder: nearly valid."""
    wrist, joints = bringup_grasp(hand)
    squeezed = joints + 0.15 * hand.flexing.float()
    return wrist, torch.minimum(torch.maximum(squeezed, hand.kinematics.lower), hand.kinematics.upper)


def test_abtta_pushes_a_penetrating_grasp_out_within_the_limits():
    hand = HandModel(load_assembly("leap"))
    shape = named_object("cylinder")
    cloud = torch.as_tensor(surface_points(shape, 512, seed=0)[0], dtype=torch.float32)
    judge = surface_points(shape, 2048, seed=1)[0]  # penetration measured on other points than the refiner's
    wrist, squeezed = squeezed_cylinder_grasp(hand)
    before = max_penetration(hand, squeezed[0].numpy(), wrist[0].numpy(), judge)
    new_wrist, new_joints = ABTTA(hand, ABTTAConfig()).refine(wrist, squeezed, cloud)
    after = max_penetration(hand, new_joints[0].numpy(), new_wrist[0].numpy(), judge)
    assert before > 0.008 and after < 0.5 * before, (before, after)
    assert torch.allclose(new_wrist[:, :3, 3], wrist[:, :3, 3])  # beta_t = 0: the wrist does not back away
    lower, upper = hand.kinematics.lower, hand.kinematics.upper
    assert bool(((new_joints >= lower - 1e-6) & (new_joints <= upper + 1e-6)).all())


def test_abtta_lifts_the_hand_above_the_support_plane():
    """A table cutting through the hand (e.g. under a grasp from below): refinement turns and opens it above."""
    hand = HandModel(load_assembly("leap"))
    cloud = torch.as_tensor(surface_points(named_object("cylinder"), 512, seed=0)[0], dtype=torch.float32)
    wrist, joints = bringup_grasp(hand)
    heights = hand.surface_points(hand.link_poses(joints, wrist))[0, :, 2]
    table = torch.tensor([0.0, 0.0, 1.0, -float(torch.quantile(heights, 0.1))])  # 10 % of the hand below it
    refiner = ABTTA(hand, ABTTAConfig())
    below = lambda w, q: float(((hand.surface_points(hand.link_poses(q, w))[0] @ table[:3] + table[3]) < 0).float().mean())  # noqa: E731
    new_wrist, new_joints = refiner.refine(wrist, joints, cloud, support=table)
    assert below(wrist, joints) > 0.09 and below(new_wrist, new_joints) < 0.01
    free_wrist, free_joints = refiner.refine(wrist, joints, cloud)  # the same grasp without a table stays put
    assert below(free_wrist, free_joints) > 0.05


def test_abtta_without_the_margin_keeps_the_contacts_of_a_squeezed_grasp():
    """The attraction term: the grasp comes out and still holds the cylinder in the harness. (With the
    default 3 mm clearance margin it comes out clear and drops this cylinder: see ABTTAConfig.)"""
    hand = HandModel(load_assembly("leap"))
    cloud = torch.as_tensor(surface_points(named_object("cylinder"), 512, seed=0)[0], dtype=torch.float32)
    wrist, squeezed = squeezed_cylinder_grasp(hand)
    refiner = ABTTA(hand, ABTTAConfig(penetration_margin=0.0))
    new_wrist, new_joints = refiner.refine(wrist, squeezed, cloud)
    assert contacts(refiner, new_wrist, new_joints, cloud) >= 0.8 * contacts(refiner, wrist, squeezed, cloud)
    harness = GraspHarness(load_assembly("leap"))
    as_grasp = lambda w, q: Grasp("cylinder", w[0].double().numpy(), dict(zip(hand.joint_names, map(float, q[0]))))  # noqa: E731
    assert not harness.evaluate(as_grasp(wrist, squeezed)).success  # too deep before
    assert harness.evaluate(as_grasp(new_wrist, new_joints)).success


def test_a_refinement_through_the_recorded_gradient_graph_repeats_the_eager_one_to_the_bit():
    """The second refinement of a shape runs the loss's gradient through a recorded graph (the first runs
    autograd): the same grasps, with a table and, for other inputs than the recording's, the same gradient."""
    hand = HandModel(load_assembly("leap"))
    cloud = torch.as_tensor(surface_points(named_object("cylinder"), 512, seed=0)[0], dtype=torch.float32)
    wrist, squeezed = squeezed_cylinder_grasp(hand)
    wrist, squeezed = wrist.expand(2, -1, -1).clone(), squeezed.expand(2, -1).clone()
    squeezed[1] += 0.05 * hand.flexing.float()  # two different grasps in one batch
    table = np.array([0.0, 0.0, 1.0, 0.06])
    refiner = ABTTA(hand, ABTTAConfig(iterations=12, repick_every=5, translation_scale=0.5))
    eager = refiner.refine(wrist, squeezed, cloud, support=table)
    assert not refiner._traced or all(graph is None for graph in refiner._traced.values())
    recorded = refiner.refine(wrist, squeezed, cloud, support=table)
    (graph,) = refiner._traced.values()
    assert isinstance(graph, torch.jit.ScriptModule)
    for a, b in zip(eager, recorded):
        assert torch.equal(a, b)
    assert not torch.equal(eager[0][:, :3, 3], wrist[:, :3, 3])  # beta_t = 0.5: the shift is a parameter
    generator = torch.Generator().manual_seed(3)
    x = torch.cat([0.05 * torch.randn(2, 6, generator=generator), squeezed + 0.1 * torch.randn(2, hand.dof, generator=generator)], 1)
    near = cloud[torch.randperm(512, generator=generator)[:128]].expand(2, -1, -1)
    targets = cloud[torch.randperm(512, generator=generator)[:len(hand.contact_points)]].expand(2, -1, -1)
    touched = torch.rand(2, len(hand.contact_points), generator=generator) < 0.3
    inputs = (x, wrist, touched, near, targets, torch.as_tensor(table, dtype=torch.float32))
    expected = refiner.gradient(*inputs)
    assert expected.abs().max() > 1 and torch.isfinite(expected).all()
    torch.testing.assert_close(graph(*inputs), expected, rtol=1e-5, atol=1e-5)
