"""T(R,O) graph, schedulers and denoiser: invariants that could fail."""

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch

from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from core.robots.kinematics import pose_matrix
from planner.grasp_models.config import SamplingConfig
from planner.grasp_models.sampling import TROSampler, palm_distance_gradient
from planner.grasp_models.schedulers import DDIMScheduler, DDPMScheduler, TimestepDraw
from planner.grasp_models.se3 import pose_to_vector, so3_exp, so3_log, vector_to_pose
from planner.grasp_models.tro_denoiser import DenoiserConfig, grown_state
from planner.grasp_models.tro_graph import (
    HandGraphSpec, denormalise_poses, link_link_edges, normalise_poses, object_link_edges, object_nodes,
)
from planner.grasp_models.tro_model import PhysicsTerm, TROConfig, TROGraspModel
from tests.helpers import Collector, random_grasps


def _poses(n, seed, scale=0.1):
    g = torch.Generator().manual_seed(seed)
    return pose_matrix(torch.randn(n, 3, generator=g, dtype=torch.float64) * scale,
                       torch.randn(n, 3, generator=g, dtype=torch.float64))


def test_se3_vectors_round_trip():
    poses = _poses(100, 0)
    assert torch.allclose(vector_to_pose(pose_to_vector(poses)), poses, atol=1e-9)
    small = torch.randn(50, 3, dtype=torch.float64) * 1e-5
    assert torch.allclose(so3_log(so3_exp(small)), small, atol=1e-12)


def test_edges_are_the_relative_transforms_of_their_nodes():
    link = pose_to_vector(_poses(6, 1)).reshape(2, 3, 6)
    centres = torch.randn(2, 4, 3, dtype=torch.float64)
    e_rr, e_or = link_link_edges(link), object_link_edges(link, centres)
    T = vector_to_pose(link)
    for b in range(2):
        for j in range(3):
            for k in range(3):
                assert torch.allclose(vector_to_pose(e_rr[b, j, k]), torch.linalg.inv(T[b, j]) @ T[b, k], atol=1e-9)
            for i in range(4):
                patch = torch.eye(4, dtype=torch.float64)
                patch[:3, 3] = centres[b, i]  # patch rotation = identity
                assert torch.allclose(vector_to_pose(e_or[b, j, i]), torch.linalg.inv(patch) @ T[b, j], atol=1e-9)
    assert torch.allclose(e_rr.diagonal(dim1=1, dim2=2), torch.zeros(2, 6, 3, dtype=torch.float64), atol=1e-6)  # a link to itself


def test_normalisation_round_trips_and_is_scale_free():
    cloud = torch.randn(2, 256, 3, dtype=torch.float64) * 0.05 + 0.01
    nodes = object_nodes(cloud, patches=8, neighbours=16)
    poses = _poses(10, 2).reshape(2, 5, 4, 4)
    assert torch.allclose(denormalise_poses(normalise_poses(poses, nodes), nodes), poses, atol=1e-9)
    big = object_nodes(cloud * 3, patches=8, neighbours=16)
    scaled = poses.clone()
    scaled[..., :3, 3] *= 3
    assert torch.allclose(normalise_poses(scaled, big), normalise_poses(poses, nodes), atol=1e-9)
    assert nodes.centres.norm(dim=-1).max() <= 1 + 1e-9 and nodes.patches.shape == (2, 8, 16, 3)


def test_noising_then_denoising_with_the_true_noise_recovers_x0():
    ddpm, ddim = DDPMScheduler(), DDIMScheduler(noise_scale=0.0)
    x0 = torch.randn(8, 25, 6, dtype=torch.float64)
    noise = torch.randn_like(x0)
    for t in (0, 300, 999):
        xt = ddpm.add_noise(x0, noise, torch.full((8,), t))
        assert torch.allclose(ddim.predict_x0(xt, noise, t), x0, atol=1e-8)
    # a full DDIM chain driven by the oracle noise of x0 lands on x0
    x = torch.randn_like(x0)
    for i, t in enumerate(ddim.timesteps.tolist()):
        x = ddim.step(x, ddim.eps_from_x0(x, x0, t), i)
    assert torch.allclose(x, x0, atol=1e-6)


def test_ddim_is_deterministic_without_noise_and_stochastic_with():
    x0 = torch.randn(4, 25, 6, dtype=torch.float64)
    run = lambda sched, seed: sched.step(x0 + 1, x0, 3, torch.Generator().manual_seed(seed))  # noqa: E731
    det = DDIMScheduler(noise_scale=0.0)
    assert torch.equal(run(det, 0), run(det, 1))
    sto = DDIMScheduler(noise_scale=0.2)
    assert not torch.equal(run(sto, 0), run(sto, 1))
    assert DDIMScheduler(steps=20).start_index(583) == 8  # conditioned sampling runs the last 12 of 20 steps


@pytest.fixture(scope="module")
def leap_model():
    hand = HandModel(load_assembly("leap"))
    spec = HandGraphSpec.from_hand_model("leap", hand, 25)
    cfg = TROConfig(denoiser=DenoiserConfig.preset("tiny"), patches=8, neighbours=16)
    torch.manual_seed(0)
    model = TROGraspModel(cfg, {"leap": spec}, {"leap": hand.link_names.index("palm_lower")})
    return hand, model


def test_padding_is_masked(leap_model):
    """Links padded to max_links with a mask: junk in the padded slots changes nothing, and the model's
    trimmed forward pass over the real links alone gives the same noise predictions."""
    hand, model = leap_model
    cloud, poses = random_grasps(hand, 2, 3)
    spec = model.hands["leap"]
    n = len(spec.link_names)
    nodes = model.object_nodes(cloud)
    psi = normalise_poses(poses, nodes)
    t = torch.tensor([10, 500])

    def padded_forward(padded):
        mask = spec.mask.expand(2, -1)
        context = model.denoiser.context(nodes, spec.link_features.expand(2, -1, -1))
        return model.denoiser(padded, t, context, mask, object_link_edges(padded, nodes.centres),
                              link_link_edges(padded))

    with torch.no_grad():
        eps = padded_forward(spec.pad(psi))
        junk = spec.pad(psi)
        junk[:, n:] = torch.randn_like(junk[:, n:]) * 5
        eps_junk = padded_forward(junk)
        trimmed = model.predict_noise(psi, t, nodes, spec)
    assert spec.mask.sum() == n < len(spec.mask)
    assert torch.allclose(eps, eps_junk, atol=1e-5)  # padded slots change nothing
    assert (eps[:, n:] == 0).all()
    assert torch.allclose(trimmed, eps[:, :n], atol=1e-5)


def test_the_samplers_traced_step_predicts_the_models_noise_on_its_current_weights():
    """The sampler runs the denoising step through a trace (per input shape): the same noise as the model's
    own step, on the model's parameters as they are now (a trace that copied them would keep stale weights
    after training moved them), with the object side computed once per run."""
    hand = HandModel(load_assembly("leap"))
    spec = HandGraphSpec.from_hand_model("leap", hand, 25)
    torch.manual_seed(1)
    model = TROGraspModel(TROConfig(denoiser=DenoiserConfig.preset("tiny"), patches=8, neighbours=16),
                          {"leap": spec}, {"leap": hand.link_names.index("palm_lower")}).eval()
    cloud, poses = random_grasps(hand, 3, 7)
    nodes = model.object_nodes(cloud)
    psi, t = normalise_poses(poses, nodes), torch.tensor([900, 300, 0])
    sampler = TROSampler(model)
    with torch.no_grad():
        before = sampler.predict_noise(psi, t, nodes, model.context(nodes, spec))
        assert torch.allclose(before, model.predict_noise(psi, t, nodes, spec), atol=1e-6)
        for p in model.denoiser.parameters():
            p.mul_(1.5)
        moved = model.predict_noise(psi, t, nodes, spec)
        assert torch.allclose(sampler.predict_noise(psi, t, nodes, model.context(nodes, spec)), moved, atol=1e-6)
        assert not torch.allclose(before, moved, atol=1e-3)


def test_ddpm_predict_x0_inverts_add_noise():
    scheduler = DDPMScheduler()
    x0 = torch.randn(5, 7, 6, dtype=torch.float64)
    noise = torch.randn_like(x0)
    t = torch.tensor([0, 10, 300, 700, 999])
    assert torch.allclose(scheduler.predict_x0(scheduler.add_noise(x0, noise, t), noise, t), x0, atol=1e-9)


def test_a_low_noise_draw_puts_its_share_below_its_step_and_the_rest_uniform():
    scheduler = DDPMScheduler()
    generator = torch.Generator().manual_seed(0)
    uniform = scheduler.sample_timesteps(40_000, generator)
    biased = scheduler.sample_timesteps(40_000, generator, TimestepDraw(low_share=0.5, low_below=200))
    assert abs(float((uniform < 200).float().mean()) - 0.2) < 0.01
    assert abs(float((biased < 200).float().mean()) - (0.5 + 0.5 * 0.2)) < 0.01  # the share, plus the uniform half's
    assert int(biased.min()) == 0 and int(biased.max()) == 999  # the uniform half still reaches every step
    with pytest.raises(ValueError, match="low_share"):
        TimestepDraw(low_share=1.5)


def test_penetration_term_counts_depth_beyond_its_margin(leap_model):
    hand, _ = leap_model
    _, poses = random_grasps(hand, 1, 3)
    probe = torch.randn(1, 4000, 3, generator=torch.Generator().manual_seed(0)) * 0.05 + poses[:, 0, :3, 3]
    depth = -hand.signed_distance(probe, poses)[0]
    deep, shallow = probe[:, depth > 0.006], probe[:, (depth > 0.0005) & (depth < 0.0015)]
    far = probe[:, depth < -0.05]
    one, zero = torch.ones(1), torch.zeros(1, dtype=torch.long)
    assert deep.shape[1] > 0 and shallow.shape[1] > 0 and far.shape[1] > 0
    assert PhysicsTerm(hand, far, poses, 1.0)(poses, one, zero) == 0
    assert PhysicsTerm(hand, shallow, poses, 1.0)(poses, one, zero) == 0  # within the 2 mm margin: contact, not penetration
    inside = PhysicsTerm(hand, deep, poses, 1.0)(poses, one, zero)
    assert inside > 0.004 * deep.shape[1]
    assert torch.isclose(PhysicsTerm(hand, deep, poses, 3.0)(poses, one, zero), 3 * inside)
    assert PhysicsTerm(hand, deep, poses, 1.0)(poses, torch.zeros(1), zero) == 0  # no weight at full noise
    gated = PhysicsTerm(hand, deep, poses, 1.0, below=100)  # the term at low noise only
    assert gated(poses, one, torch.tensor([99])) == inside and gated(poses, one, torch.tensor([100])) == 0


def test_contact_term_holds_the_grasps_contacts_at_the_estimate(leap_model):
    """The palmar points that touch the cloud in the batch's grasp: zero while they touch at the estimate, their
    summed distance when the estimate backs off; points that touch only at the estimate count nothing."""
    hand, _ = leap_model
    _, poses = random_grasps(hand, 1, 4)
    candidates = hand.contact_candidates(poses)
    cloud = candidates[:, :5] + 0.001  # five candidates touch (1.7 mm; a neighbour or two within 5 mm too)
    one, zero = torch.ones(1), torch.zeros(1, dtype=torch.long)
    term = PhysicsTerm(hand, cloud, poses, 0.0, contact_weight=1.0)
    held = term(poses, one, zero)
    assert held < 0.015
    backed_off = poses.clone()
    backed_off[..., :3, 3] += torch.tensor([0.0, 0.0, 0.02])
    assert term(backed_off, one, zero) > held + 5 * 0.015
    untouched = PhysicsTerm(hand, cloud, backed_off, 0.0, contact_weight=1.0)  # the "grasp" touches nothing
    assert untouched(poses, one, zero) == 0


def test_the_penetration_term_adds_to_eq15_and_trains_the_denoiser(leap_model):
    hand, model = leap_model
    cloud, poses = random_grasps(hand, 4, 5)
    cloud = cloud * 0.2 + poses[:, :1, :3, 3]  # object points among the links: every grasp penetrates
    nodes = model.object_nodes(cloud)
    plain = model.loss(nodes, poses, "leap", torch.Generator().manual_seed(7))
    zero = model.loss(nodes, poses, "leap", torch.Generator().manual_seed(7), PhysicsTerm(hand, cloud, poses, 0.0))
    with_term = model.loss(nodes, poses, "leap", torch.Generator().manual_seed(7), PhysicsTerm(hand, cloud, poses, 10.0))
    assert torch.isclose(zero, plain) and with_term > plain
    model.zero_grad()
    (with_term - plain).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.denoiser.parameters())
    model.zero_grad()


def test_a_grown_model_starts_as_the_trained_one_and_its_added_depth_learns(leap_model):
    """grown_state lays a trained 2-layer denoiser into 3 layers: the same noise predictions (the added layer
    and the old last layer's new edge update add zero), and a training step moves the added layer."""
    hand, model = leap_model[0], copy.deepcopy(leap_model[1])  # the fixture is shared: perturb a copy
    with torch.no_grad():  # trained-looking weights: no zeros anywhere for the growth to hide behind
        for p in model.denoiser.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    deep_cfg = replace(model.config, denoiser=replace(model.config.denoiser, layers=3))
    torch.manual_seed(1)
    deep = TROGraspModel(deep_cfg, model.hands, model.palm_links)
    deep.denoiser.load_state_dict(grown_state(model.denoiser.state_dict(), deep.denoiser))
    cloud, poses = random_grasps(hand, 3, 6)
    nodes = model.object_nodes(cloud)
    psi, t = normalise_poses(poses, nodes), torch.tensor([5, 300, 900])
    with torch.no_grad():
        assert torch.allclose(deep.predict_noise(psi, t, nodes, deep.hands["leap"]),
                              model.predict_noise(psi, t, nodes, model.hands["leap"]), atol=1e-6)
    added = deep.denoiser.layers[2].robot_robot.node_mlp[2].weight
    assert (added == 0).all()
    optimiser = torch.optim.Adam(deep.denoiser.parameters(), lr=1e-3)
    for step in range(2):  # the head learns to read the added layer first, then the layer learns
        optimiser.zero_grad()
        deep.loss(nodes, poses, "leap", torch.Generator().manual_seed(step)).backward()
        optimiser.step()
    assert added.abs().sum() > 0
    with pytest.raises(ValueError, match="does not grow into 2 layers"):
        grown_state(deep.denoiser.state_dict(), model.denoiser)


def test_a_tiny_model_overfits_a_handful_of_grasps(leap_model):
    hand, model = leap_model
    cloud, poses = random_grasps(hand, 4, 4)
    nodes = model.object_nodes(cloud)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    fixed = lambda: model.loss(nodes, poses, "leap", torch.Generator().manual_seed(123))  # noqa: E731
    with torch.no_grad():
        before = fixed().item()
    for _ in range(150):
        loss = model.loss(nodes, poses, "leap", g)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        after = fixed().item()
    assert after < before / 4


def test_sampling_shapes_and_palm_guidance(leap_model):
    hand, model = leap_model
    cloud, poses = random_grasps(hand, 3, 5)
    palm = model.palm_links["leap"]
    nodes = model.object_nodes(cloud)
    sample = TROSampler(model, SamplingConfig(steps=10))
    free = sample(nodes, "leap", torch.Generator().manual_seed(0))
    guided = sample(nodes, "leap", torch.Generator().manual_seed(0), condition=poses)
    assert free.shape == guided.shape == (3, len(hand.link_names), 4, 4)
    assert torch.isfinite(guided).all()

    def palm_error(x):
        r = poses[:, palm, :3, :3] @ x[:, palm, :3, :3].transpose(-1, -2)
        return torch.acos(((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))

    assert palm_error(guided).mean() < palm_error(free).mean()


def test_the_recorded_palm_guidance_gradient_is_autograds_at_other_inputs(leap_model):
    hand, model = leap_model
    palm = model.palm_links["leap"]
    sample = TROSampler(model)
    generator = torch.Generator().manual_seed(1)
    shape = (3, len(hand.link_names), 6)
    sample.palm_gradient(torch.randn(shape, generator=generator), so3_exp(torch.randn(3, 3, generator=generator)), palm)
    x0, target = torch.randn(shape, generator=generator), so3_exp(torch.randn(3, 3, generator=generator))
    recorded = sample.palm_gradient(x0, target, palm)
    expected = palm_distance_gradient(x0, target, palm)
    assert len(sample._guidance) == 1 and expected[:, palm, 3:].abs().min() > 0
    assert expected.abs().sum() == expected[:, palm, 3:].abs().sum()  # only the palm's rotation is guided
    torch.testing.assert_close(recorded, expected, rtol=1e-5, atol=1e-6)


def test_a_conditioned_run_denoises_from_t_star_on_its_own_grid(leap_model, monkeypatch):
    """Unconditioned sampling walks `steps`; a conditioned one the steps of `condition_steps`'s grid at or
    below t* (20 -> 550, 500, ..., 0: 12; 10 -> 500, ..., 0: 6)."""
    hand, model = leap_model
    cloud, poses = random_grasps(hand, 2, 5)
    nodes = model.object_nodes(cloud)
    calls = []
    for condition_steps, expected in ((20, 12), (10, 6)):
        calls.clear()
        sample = TROSampler(model, SamplingConfig(steps=20, condition_t=583, condition_steps=condition_steps))
        real = sample.predict_noise
        monkeypatch.setattr(sample, "predict_noise", lambda x, t, *a, real=real: calls.append(int(t[0])) or real(x, t, *a))
        assert torch.isfinite(sample(nodes, "leap", torch.Generator().manual_seed(0), condition=poses)).all()
        assert len(calls) == expected and calls[0] <= 583 and calls[-1] == 0
        calls.clear()
        sample(nodes, "leap", torch.Generator().manual_seed(0))
        assert len(calls) == 20


def test_grasp_model_node_closes_the_loop(tmp_path):
    """Wiring: a (tiny, untrained) checkpoint behind the node; object points in, ranked candidates out,
    each update conditioned on the previous best; bad input is a status event, not a crash."""
    from core.messages import ObjectTrack
    from planner.grasp_models.weights import build_model, save_checkpoint
    from planner.nodes.grasping import GraspModelNode, GraspModelParams

    model, _ = build_model("tiny", ["leap"])
    path = save_checkpoint(model.denoiser, tmp_path / "tiny.safetensors", {"preset": "tiny", "hands": ["leap"]})
    io = Collector()
    node = GraspModelNode(GraspModelParams(checkpoint=str(path), count=4), io)
    node.start()
    points = np.random.default_rng(0).normal(0, 0.03, (512, 3))
    node.on_message("track", ObjectTrack(7, "link_base", "tracking", "", np.eye(4), points))
    (port, grasps), = io.out
    assert port == "grasps" and grasps.joints.shape == (4, 16) and grasps.link_poses.shape[:2] == (4, len(grasps.link_names))
    assert grasps.stamp_ns == 7 and grasps.frame_id == "object" and np.all(np.diff(grasps.scores) <= 0)
    assert node.previous is not None
    node.on_message("track", ObjectTrack(8, "link_base", "tracking", "", np.eye(4), points))  # conditioned update
    assert len(io.out) == 2 and node.updates == 2
    node.on_message("track", ObjectTrack(9, "link_base", "lost", "", np.eye(4), None))  # nothing to do
    bad = points.copy()
    bad[0] = np.nan
    node.on_message("track", ObjectTrack(10, "link_base", "tracking", "", np.eye(4), bad))
    assert len(io.out) == 2 and io.events[-1][1] == "grasp_model_error"


def test_grasp_model_node_first_update_asks_for_the_approach(tmp_path):
    """The approach is set along the base frame's axes at the object's centre, whichever way the tracker's
    object frame is turned: the condition's palm, mapped back to the base, sits where the approach says -
    by default the hand config's approaches."""
    from scipy.spatial.transform import Rotation

    from core.messages import ObjectTrack
    from core.robots.config import load_robot_config
    from planner.grasp_models.weights import build_model, save_checkpoint
    from planner.nodes.grasping import Approach, GraspModelNode, GraspModelParams

    model, hands = build_model("tiny", ["leap"])
    path = save_checkpoint(model.denoiser, tmp_path / "tiny.safetensors", {"preset": "tiny", "hands": ["leap"]})
    node = GraspModelNode(GraspModelParams(checkpoint=str(path), count=2), Collector())
    node.start()
    approaches = [a for a in load_robot_config("leap", "hand").approaches if a.takes(None)]
    assert len(approaches) == 2  # an object of unknown height: the side and the steep approach
    palm = hands["leap"].link_names.index(hands["leap"].kinematics.assembly.palm_link)
    for yaw in (0.0, 1.2, -2.5):
        object_pose = np.eye(4)
        object_pose[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
        object_pose[:3, 3] = [0.5, 0.1, 0.08]
        condition = node.approach_condition(object_pose)
        assert condition.shape == (2, len(hands["leap"].link_names), 4, 4)
        for k, approach in enumerate(approaches):
            in_base = object_pose @ condition[k, palm]
            assert np.allclose(in_base[:3, 3], np.array([0.5, 0.1, 0.08]) + approach.palm_xyz, atol=1e-5)
            assert np.allclose(in_base[:3, :3], Rotation.from_euler("xyz", approach.palm_rpy).as_matrix(), atol=1e-5)
    # two approaches and the previous grasp share the batch evenly
    two = GraspModelNode(GraspModelParams(checkpoint=str(path), count=6, approaches=[
        Approach((-0.065, 0.0, 0.05), (1.5708, 0.0, -1.5708)), Approach((-0.03, 0.0, 0.08), (0.35, 0.0, -1.5708))]),
        Collector())
    two.start()
    track = ObjectTrack(1, "link_base", "tracking", "", object_pose, np.zeros((64, 3)))
    approaches = two.approach_condition(object_pose)
    assert np.array_equal(two.conditions(track), approaches[[0, 0, 0, 1, 1, 1]])
    two.previous = approaches[1] + 1.0
    assert np.array_equal(two.conditions(track), np.stack([two.previous] * 2 + [approaches[0]] * 2 + [approaches[1]] * 2))
    assert not np.allclose(approaches[0], node.approach_condition(object_pose)[0])  # the node's own, not the config's


def test_an_object_lying_low_is_approached_from_above_instead_of_the_side(tmp_path):
    """Approaches with height bounds condition the batch only for an object whose tracked top is within them:
    a lying hammer takes the steep approach and the one from above, a standing bottle the side and the steep
    one, as does an object whose table is not yet seen; approaches that all have bounds are refused."""
    from scipy.spatial.transform import Rotation

    from core.messages import ObjectTrack
    from planner.grasp_models.weights import build_model, save_checkpoint
    from planner.nodes.grasping import Approach, GraspModelNode, GraspModelParams

    model, _ = build_model("tiny", ["leap"])
    path = save_checkpoint(model.denoiser, tmp_path / "tiny.safetensors", {"preset": "tiny", "hands": ["leap"]})
    side = Approach((-0.065, 0.0, 0.05), (1.0472, 0.0, -1.5708), min_height=0.045)
    steep = Approach((-0.03, 0.0, 0.08), (0.35, 0.0, -1.5708))
    above = Approach((0.0, 0.0, 0.085), (0.0, 0.0, -1.5708), max_height=0.045)
    node = GraspModelNode(GraspModelParams(checkpoint=str(path), count=4, approaches=[side, steep, above]), Collector())
    node.start()
    table = np.array([0.0, 0.0, 1.0, -0.02])  # z = 2 cm
    rng = np.random.default_rng(0)
    pose = np.eye(4)
    pose[:3, 3] = [0.5, 0.0, 0.04]
    lying = rng.uniform([-0.07, -0.02, -0.017], [0.07, 0.02, 0.017], (200, 3))  # top 3.7 cm above the table
    standing = rng.uniform([-0.03, -0.03, -0.02], [0.03, 0.03, 0.10], (200, 3))  # top 12 cm above it
    tracks = {name: ObjectTrack(1, "link_base", "tracking", "", pose, points, support_plane=table)
              for name, points in (("lying", lying), ("standing", standing))}
    assert node.height(tracks["lying"]) == pytest.approx(0.037, abs=1e-3)
    assert node.height(tracks["standing"]) == pytest.approx(0.12, abs=2e-3)
    turned = pose.copy()  # the tracker's object frame turned any way: the same points in base, the same height
    turned[:3, :3] = Rotation.from_euler("xyz", [1.1, -0.4, 2.0]).as_matrix()
    in_turned = (lying + pose[:3, 3] - turned[:3, 3]) @ turned[:3, :3]
    assert node.height(replace(tracks["lying"], pose=turned, points=in_turned)) == pytest.approx(node.height(tracks["lying"]))
    tall, low = node.approach_condition(pose, 0.12), node.approach_condition(pose, 0.03)
    assert len(tall) == len(low) == 2 and np.array_equal(tall[1], low[0])  # the steep approach in both
    assert not np.allclose(tall[0], low[1])
    assert np.array_equal(node.conditions(tracks["lying"]), low[[0, 0, 1, 1]])
    assert np.array_equal(node.conditions(tracks["standing"]), tall[[0, 0, 1, 1]])
    unseen = ObjectTrack(1, "link_base", "tracking", "", pose, lying)  # no table yet: the height is not known
    assert node.height(unseen) is None and np.array_equal(node.conditions(unseen), node.conditions(tracks["standing"]))
    bounded = GraspModelNode(GraspModelParams(checkpoint=str(path), approaches=[side, above]), Collector())
    with pytest.raises(ValueError, match="every approach of leap has a min_height or a max_height"):
        bounded.start()


def test_each_hands_approaches_place_the_hand_alike():
    """The hands' palm frames differ; their approaches are LEAP's carried by the offset between the two
    bringup grasps of the same cylinder, so both hands start from the same side at the same tilt."""
    from core.poses import pose_from_xyz_rpy
    from core.robots.config import load_robot_config

    leap, allegro = load_robot_config("leap", "hand"), load_robot_config("allegro", "hand")
    offset = (np.linalg.inv(pose_from_xyz_rpy(leap.bringup_grasp.palm_xyz, leap.bringup_grasp.palm_rpy))
              @ pose_from_xyz_rpy(allegro.bringup_grasp.palm_xyz, allegro.bringup_grasp.palm_rpy))
    assert len(leap.approaches) == len(allegro.approaches) == 3
    for a, b in zip(leap.approaches, allegro.approaches):
        assert (a.min_height, a.max_height) == (b.min_height, b.max_height)
        carried = pose_from_xyz_rpy(a.palm_xyz, a.palm_rpy) @ offset
        np.testing.assert_allclose(pose_from_xyz_rpy(b.palm_xyz, b.palm_rpy), carried, atol=2e-4)


def test_grasp_model_node_completes_the_view_behind_for_refinement(tmp_path):
    """With the camera's pose from tf, the node hands AB-TTA the track's view completed behind it (its mirror
    image across the line of sight, both dropped onto the table), in the object frame."""
    from scipy.spatial.transform import Rotation

    from core.messages import ObjectTrack, Transform, Transforms
    from planner.grasp_models.weights import build_model, save_checkpoint
    from planner.nodes.grasping import GraspModelNode, GraspModelParams

    model, _ = build_model("tiny", ["leap"])
    path = save_checkpoint(model.denoiser, tmp_path / "tiny.safetensors", {"preset": "tiny", "hands": ["leap"]})
    io = Collector()
    node = GraspModelNode(GraspModelParams(checkpoint=str(path), count=2, complete_view=True), io)
    node.start()
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", 0.7).as_matrix()  # the tracker's frame, turned
    pose[:3, 3] = [0.5, 0.0, 0.06]
    angle = np.random.default_rng(0).uniform(-0.5 * np.pi, 0.5 * np.pi, 400)  # the half of a cylinder facing +x
    height = np.random.default_rng(1).uniform(-0.06, 0.06, 400)
    in_base = np.column_stack([0.5 + 0.03 * np.cos(angle), 0.03 * np.sin(angle), 0.06 + height])
    points = (in_base - pose[:3, 3]) @ pose[:3, :3]
    track = ObjectTrack(1, "link_base", "tracking", "", pose, points, support_plane=np.array([0.0, 0.0, 1.0, 0.0]))
    assert node.completed_view(track) is None  # no camera pose yet: the view alone
    camera = np.eye(4)
    camera[:3, 3] = [0.95, 0.0, 0.65]
    node.on_message("tf", Transforms(0, (Transform("link_base", "camera_depth_optical_frame", camera),)))
    solid = node.completed_view(track) @ pose[:3, :3].T + pose[:3, 3]
    assert len(solid) == 4 * len(points)
    assert solid[:, 0].min() == pytest.approx(0.47, abs=0.005)  # the hidden back, mirrored
    assert solid[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # dropped onto the table
    node.on_message("track", track)
    assert [port for port, _ in io.out] == ["grasps"]


def test_grasp_model_node_maps_the_table_into_the_object_frame():
    """Every point is as high above the table in the object frame as in the base frame."""
    from scipy.spatial.transform import Rotation

    from core.messages import ObjectTrack
    from planner.nodes.grasping import GraspModelNode

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 2.0]).as_matrix()  # the tracker's frame, any way round
    pose[:3, 3] = [0.5, -0.1, 0.06]
    table = np.array([0.0, 0.0, 1.0, -0.01])  # z = 1 cm in the base
    track = ObjectTrack(1, "link_base", "tracking", "", pose, np.zeros((64, 3)), support_plane=table)
    support = GraspModelNode.support(track)
    points = np.random.default_rng(0).normal(scale=0.1, size=(20, 3))
    in_base = points @ pose[:3, :3].T + pose[:3, 3]
    assert np.allclose(points @ support[:3] + support[3], in_base @ table[:3] + table[3])
    assert GraspModelNode.support(ObjectTrack(1, "link_base", "lost", "", pose, None)) is None


@pytest.mark.slow
def test_sampler_reproduces_an_overfit_grasp():
    """The sampler, not only the loss: a tiny model trained on one grasp samples it back (~4 mm mean link
    error after 1,500 steps, ~4 min on one core). Tells under-training apart from a broken sampler."""
    from core.robots.hand_ik import HandIK

    hand = HandModel(load_assembly("leap"))
    spec = HandGraphSpec.from_hand_model("leap", hand, 25)
    torch.manual_seed(0)
    model = TROGraspModel(TROConfig(denoiser=DenoiserConfig.preset("tiny"), patches=8, neighbours=16),
                          {"leap": spec}, {"leap": hand.link_names.index("palm_lower")})
    cloud, poses = random_grasps(hand, 1, 4)
    nodes = model.object_nodes(cloud.expand(16, -1, -1))
    optimiser = torch.optim.Adam(model.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(1500):
        loss = model.loss(nodes, poses.expand(16, -1, -1, -1), "leap", g)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    out = TROSampler(model)(model.object_nodes(cloud.expand(4, -1, -1)), "leap", torch.Generator().manual_seed(1))
    error = (out[..., :3, 3] - poses[..., :3, 3]).norm(dim=-1)
    assert error.mean() < 0.01 and error.max() < 0.03
    assert HandIK(hand).solve(out).position_error.max() < 0.03


@pytest.mark.parametrize("hand", ["leap", "allegro"])
def test_shipped_checkpoint_generates_grasps_for_a_procedural_object(hand, tmp_path, capsys):
    """Out of the box for each hand: `deploy grasp --hand H` finds the hand's shipped model."""
    import json

    from core.object_set import load_object_set
    from deploy.cli import main as deploy
    from planner.grasp_models import SHIPPED_CHECKPOINTS

    shipped = SHIPPED_CHECKPOINTS["tro"][hand]
    assert shipped.is_file() and shipped.stat().st_size <= 50e6
    object_id = load_object_set().recipes("test")[0].id  # never trained on
    assert deploy(["grasp", "--hand", hand, "--object", object_id, "-n", "4", "--out", str(tmp_path)]) == 0
    assert f"4 {hand} grasps for" in capsys.readouterr().out
    grasps = json.loads((tmp_path / "grasps.json").read_text())["grasps"]
    arrays = np.load(tmp_path / "grasps.npz")
    assert len(grasps) == 4 and {g["object"] for g in grasps} == {object_id}
    # the sampled link poses are a hand to within ~1 cm: medians of the worst-link IK residual over 16 grasps
    # were 5.6-11.5 mm on the first test objects (2026-12-15)
    assert np.isfinite(arrays["link_poses"]).all() and np.median(arrays["ik_error"]) < 0.015
    assert (tmp_path / "grasps.png").stat().st_size > 10_000


def test_a_hand_without_a_shipped_model_is_named(tmp_path, capsys):
    from deploy.cli import main as deploy

    assert deploy(["grasp", "--model", "dgtr", "--hand", "allegro", "--object", "cylinder", "--out", str(tmp_path)]) == 2
    assert "no shipped dgtr model for the 'allegro' hand (shipped for ['leap'])" in capsys.readouterr().err


def test_refinement_keeps_the_hand_out_of_points_the_model_did_not_see():
    """refine_cloud: the model sees one side of the cylinder, AB-TTA the whole of it (e.g. a view completed
    behind): the refined hands go less deep into the whole cylinder than those refined on the side alone."""
    from core.object_set import named_object
    from core.objects import surface_points
    from planner.grasp_models import DEFAULT_CHECKPOINT
    from planner.grasp_models.config import ABTTAConfig
    from planner.grasp_models.inference import GraspGenerator

    generator = GraspGenerator.from_checkpoint(DEFAULT_CHECKPOINT, refine=ABTTAConfig())
    whole, normals = surface_points(named_object("cylinder"), 1024, seed=0)
    side = whole[normals[:, 0] > 0][:512]
    hand = generator.hands["leap"]

    def depth(grasps):
        links = torch.as_tensor(grasps.link_poses, dtype=hand.dtype)
        points = torch.as_tensor(whole, dtype=hand.dtype)[None].expand(len(links), -1, -1)
        return float((-hand.signed_distance(points, links)).amax(-1).clamp(min=0).mean())

    seen_only = generator.generate(side, "leap", 8, seed=0)
    completed = generator.generate(side, "leap", 8, seed=0, refine_cloud=whole)
    assert depth(completed) < depth(seen_only)
    with pytest.raises(ValueError, match="refine_cloud must be finite"):
        generator.generate(side, "leap", 2, refine_cloud=np.full((4, 3), np.nan))
