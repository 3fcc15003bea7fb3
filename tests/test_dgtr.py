"""DGTR (the second seed paper): one pass gives N grasps inside the hand's ranges; the Hungarian matching,
DSMT's static matches, the instability measure and the regression loss do what Sec. 3.3-3.5 say."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from planner.grasp_models.dgtr import (
    DGTR, DGTRConfig, GraspSet, StaticMatches, match, matching_instability, pair_costs, regression_loss,
)


@pytest.fixture(scope="module")
def leap():
    kinematics = HandModel(load_assembly("leap")).kinematics
    torch.manual_seed(0)
    return DGTR(DGTRConfig.preset("tiny"), kinematics.lower.float(), kinematics.upper.float()), kinematics


def test_one_pass_gives_n_grasps_inside_the_hands_ranges(leap):
    model, kinematics = leap
    grasps = model(torch.randn(2, 128, 3) * 0.04)
    n = model.config.queries
    assert grasps.translation.shape == (2, n, 3) and grasps.rotation.shape == (2, n, 4)
    assert grasps.joints.shape == (2, n, len(kinematics.lower))
    assert grasps.translation.abs().max() <= model.config.translation_range
    assert torch.allclose(grasps.rotation.norm(dim=-1), torch.ones(2, n), atol=1e-6)
    assert (grasps.joints >= kinematics.lower.float() - 1e-6).all() and (grasps.joints <= kinematics.upper.float() + 1e-6).all()
    assert grasps.translation[0].std(0).sum() > 0  # the queries differ from each other


def test_the_encoder_tells_objects_apart_where_metres_and_no_norm_did_not():
    """The encoder's pooled features of a cylinder and a box differ by a third of their size; with the cloud
    in metres and no batch norm (the first shipped model's encoder) by a thousandth: every object got the
    same grasps."""
    from dataclasses import replace

    from core.object_set import named_object
    from core.objects import surface_points

    kinematics = HandModel(load_assembly("leap")).kinematics
    clouds = torch.stack([torch.as_tensor(surface_points(named_object(n), 256, seed=0)[0], dtype=torch.float32)
                          for n in ("cylinder", "box")])

    def relative_difference(config):
        torch.manual_seed(0)
        model = DGTR(config, kinematics.lower.float(), kinematics.upper.float()).train()
        with torch.no_grad():
            pooled = model.encode(clouds)[1].amax(1)
        return float((pooled[0] - pooled[1]).norm() / pooled.norm(dim=-1).mean())

    config = DGTRConfig.preset("cpu")
    assert relative_difference(config) > 0.1
    assert relative_difference(replace(config, point_scale=1.0, encoder_norm=False)) < 0.01


def test_errors_are_measured_in_units_of_the_heads_ranges(leap):
    """A wrist 5 cm off costs more than one turned 20 deg (in metres it cost a fiftieth of it), and past 1 %
    of a range the cost grows linearly (a constant gradient, not smooth L1's vanishing quadratic)."""
    model, _ = leap
    scale = model.grasp_scale()
    home = torch.as_tensor(load_assembly("leap").home(), dtype=torch.float32)
    identity = torch.tensor([1.0, 0.0, 0.0, 0.0])
    turned = torch.as_tensor(np.roll(Rotation.from_euler("z", 20, degrees=True).as_quat(), 1), dtype=torch.float32)

    def grasps(translations, rotations):
        return GraspSet(torch.stack(translations)[None], torch.stack(rotations)[None], home.expand(len(translations), -1)[None])

    target = grasps([torch.zeros(3)], [identity])
    pred = grasps([torch.tensor([0.05, 0.0, 0.0]), torch.zeros(3)], [identity, turned])
    cost = pair_costs(pred, target, 0, scale)[:, 0]
    assert cost[0] > cost[1] > 0
    t = [scale.error(torch.tensor([[d, 0.0, 0.0]]), torch.zeros(1, 3), home[None], home[None])[0] for d in (0.02, 0.04, 0.06)]
    assert float(t[2] - t[1]) == pytest.approx(float(t[1] - t[0]), rel=1e-4)


def test_a_checkpoint_without_the_new_fields_loads_as_it_was_trained():
    """Metadata from before point_scale and encoder_norm means metres and no norm layers (the first shipped
    DGTR's weights have none); a new config round-trips its own fields; the shipped file loads whole."""
    from dataclasses import asdict

    from planner.grasp_models import SHIPPED_CHECKPOINTS
    from planner.grasp_models.weights import checkpoint_metadata, load_dgtr_checkpoint

    new = DGTRConfig.preset("cpu")
    saved = json.loads(json.dumps(asdict(new)))
    assert DGTRConfig.from_metadata("cpu", saved) == new
    old = {k: v for k, v in saved.items() if k not in ("point_scale", "encoder_norm")}
    legacy = DGTRConfig.from_metadata("cpu", old)
    assert legacy.point_scale == 1.0 and not legacy.encoder_norm and legacy.width == new.width
    path = SHIPPED_CHECKPOINTS["dgtr"]["leap"]
    model, _, _ = load_dgtr_checkpoint(path)  # a strict state-dict load: norm layers present iff trained with them
    assert model.config == DGTRConfig.from_metadata("cpu", checkpoint_metadata(path)["dgtr"])


def test_wrist_poses_follow_the_quaternions():
    quaternions = Rotation.random(5, random_state=1).as_quat()  # x, y, z, w
    wxyz = torch.as_tensor(np.roll(quaternions, 1, axis=1))[None]
    grasps = GraspSet(torch.ones(1, 5, 3), wxyz, torch.zeros(1, 5, 2))
    poses = grasps.wrist_poses()[0].numpy()
    assert np.allclose(poses[:, :3, :3], Rotation.from_quat(quaternions).as_matrix(), atol=1e-9)
    assert np.allclose(poses[:, :3, 3], 1.0) and np.allclose(poses[:, 3], [0, 0, 0, 1])


def targets_from(grasps: GraspSet, order) -> GraspSet:
    index = torch.as_tensor(order)
    return GraspSet(grasps.translation[:, index].detach(), grasps.rotation[:, index].detach(), grasps.joints[:, index].detach())


def test_the_hungarian_matching_finds_a_shuffled_copy_and_leaves_extra_queries_unmatched(leap):
    model, _ = leap
    grasps = model(torch.randn(1, 128, 3) * 0.04)
    order = np.random.default_rng(0).permutation(model.config.queries)
    scale = model.grasp_scale()
    assigned = match(grasps, targets_from(grasps, order), scale)[0]
    assert (order[assigned] == np.arange(model.config.queries)).all()  # prediction i matched to its own copy
    few = match(grasps, targets_from(grasps, order[:5]), scale)[0]
    assert (few >= 0).sum() == 5 and sorted(few[few >= 0]) == list(range(5))
    assert regression_loss(grasps, targets_from(grasps, order), [assigned], scale) < 1e-6


def test_matching_instability_and_static_matches():
    a = [np.array([0, 1, 2, 3]), np.array([1, 0, -1, 2])]
    assert matching_instability(a, a) == 0.0
    assert matching_instability(a, [np.array([1, 0, 2, 3]), np.array([1, 0, 2, -1])]) == pytest.approx(2 / 6)
    static = StaticMatches()
    static.record(["mug", "box"], a)
    assert [m.tolist() for m in static.get(["box", "mug"])] == [a[1].tolist(), a[0].tolist()] and len(static) == 2
    with pytest.raises(KeyError, match="cup"):
        static.get(["cup"])


def test_a_few_steps_on_one_object_fit_its_grasps(leap):
    """The loss can fall: the tiny model, one object, its 16 target grasps, static matches (DSMT's later
    stages), 60 Adam steps."""
    model, kinematics = leap
    torch.manual_seed(1)
    cloud = torch.randn(1, 128, 3) * 0.04
    n, dof = model.config.queries, len(kinematics.lower)
    lower, upper = kinematics.lower.float(), kinematics.upper.float()
    target = GraspSet(torch.rand(1, n, 3) * 0.2 - 0.1, torch.nn.functional.normalize(torch.randn(1, n, 4), dim=-1),
                      lower + torch.rand(1, n, dof) * (upper - lower))
    optimiser = torch.optim.Adam(model.parameters(), lr=2e-3)
    static = StaticMatches()
    scale = model.grasp_scale()
    static.record(["obj"], match(model(cloud), target, scale))
    first = None
    for _ in range(60):
        loss = regression_loss(model(cloud), target, static.get(["obj"]), scale)
        first = float(loss.detach()) if first is None else first
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert float(loss.detach()) < 0.5 * first, (first, float(loss.detach()))


def test_the_hand_terms_see_a_hand_inside_the_object_and_one_beside_it(leap):
    """The same grasp as prediction and target: chamfer 0; moved into the object's points it penetrates, and
    a contact-distance term counts only contact candidates near the object."""
    from core.robots.hand_model import SelfPenetration
    from planner.grasp_models.dgtr import grasp_loss, hand_losses

    model, kinematics = leap
    hand = HandModel(load_assembly("leap"))
    spen = SelfPenetration(hand)
    home = torch.as_tensor(load_assembly("leap").home(), dtype=torch.float32)
    far = GraspSet(torch.tensor([[[0.2, 0.0, 0.0]]]), torch.tensor([[[1.0, 0.0, 0.0, 0.0]]]), home[None, None])
    inside = GraspSet(torch.zeros(1, 1, 3), torch.tensor([[[1.0, 0.0, 0.0, 0.0]]]), home[None, None])
    surface = hand.surface_points(hand.link_poses(home[None].to(hand.dtype), torch.eye(4, dtype=hand.dtype)[None]))
    cloud = surface[:, ::7].float()  # object points on the hand's own surface at the origin
    one = [np.array([0])]
    apart = hand_losses(hand, spen, far, far, one, cloud)
    overlap = hand_losses(hand, spen, inside, inside, one, cloud)
    assert float(apart["chamfer"]) < 1e-8 and float(overlap["chamfer"]) < 1e-8  # float32 rounding only
    assert float(apart["penetration"]) == 0.0 and float(apart["distance"]) == 0.0  # 20 cm away: nothing near
    assert float(overlap["distance"]) > 0.0  # contact candidates within tau of the points on the hand
    deep = 0.5 * cloud + 0.5 * surface.mean(1, keepdim=True).float()  # the same points pulled towards the hand's middle
    assert float(hand_losses(hand, spen, inside, inside, one, deep)["penetration"]) > 0.0  # points pulled into the hand
    total, terms = grasp_loss(far, far, one, model.grasp_scale(), hand, spen, cloud)
    assert set(terms) == {"chamfer", "self_penetration", "penetration", "distance", "regression"} and float(total) >= 0


def test_dsmt_runs_its_three_stages_records_static_matches_and_resumes(tmp_path):
    """One epoch of each stage on three objects of the dataset: the log names the stages, every object has a
    recorded match after DMT, the checkpoint names the model and the run picks up where it stopped."""
    import csv
    from dataclasses import replace
    from pathlib import Path

    from core.object_set import load_object_set
    from planner.grasp_data.dataset import load_split
    from planner.grasp_data.loader import ObjectClouds
    from planner.grasp_models.dgtr_train import DSMTConfig, DSMTTrainer

    repo = Path(__file__).resolve().parents[1]
    shards = [s for s in load_split(repo / "data" / "grasps", "leap", "train")][:3]
    config = DSMTConfig(preset="tiny", out=str(tmp_path / "run"), targets=4, objects_per_batch=2, dynamic_epochs=1,
                        warmup_epochs=1, penetration_epochs=1, steps_per_epoch=2, lr=1e-3)
    trainer = DSMTTrainer(config, shards, ObjectClouds(load_object_set(), points=128))
    path = trainer.run()
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert [r["stage"] for r in rows] == ["dmt", "smw", "smpt"]
    assert float(rows[2]["penetration"]) >= 0 and all(np.isfinite(float(r["loss"])) for r in rows)
    assert len(trainer.static) == len(trainer.ids) == len({s.object_id for s in shards})
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    assert json.loads(meta["model"]) == "dgtr" and json.loads(meta["epoch"]) == 3
    again = DSMTTrainer(config, shards, ObjectClouds(load_object_set(), points=128))
    assert again.resumed and again.epoch == 3 and again.static.as_dict() == trainer.static.as_dict()
    assert {p.name for p in (tmp_path / "run").iterdir()} >= {"dmt.safetensors", "dmt_state.pt", "smw.safetensors",
                                                               "smw_state.pt"}  # each stage's end kept
    # the ablation without static matching, begun at the run's DMT end: each later stage matched dynamically
    ablation = DSMTTrainer(replace(config, out=str(tmp_path / "ablation"), static_matching=False, steps_per_epoch=3,
                                   start_from=str(tmp_path / "run" / "dmt.safetensors")),
                           shards, ObjectClouds(load_object_set(), points=128))
    assert ablation.resumed and ablation.epoch == 1
    ablation.run()
    rows = list(csv.DictReader((tmp_path / "ablation" / "log.csv").open()))
    assert [r["stage"] for r in rows] == ["smw", "smpt"] and float(rows[0]["matching_instability"]) >= 0
    with pytest.raises(FileNotFoundError, match="nowhere_state.pt"):
        DSMTTrainer(replace(config, out=str(tmp_path / "other"), start_from=str(tmp_path / "nowhere.safetensors")),
                    shards, ObjectClouds(load_object_set(), points=128))
    with pytest.raises(ValueError, match="another DGTR config"):  # a run's folder holds a model of another shape:
        DSMTTrainer(replace(config, preset="cpu"), shards, ObjectClouds(load_object_set(), points=128))  # refused by name


def test_a_dgtr_checkpoint_generates_and_refines_like_tro(tmp_path, capsys):
    """The generator reads the model from the checkpoint's metadata: more grasps than queries take more
    passes, joints stay in range, refinement runs, and what DGTR cannot do (a condition, another hand, the
    other model's name) is refused by name."""
    from pathlib import Path

    from core.object_set import load_object_set, named_object
    from core.objects import surface_points
    from planner.grasp_data.dataset import load_split
    from planner.grasp_data.loader import ObjectClouds
    from planner.grasp_models.config import ABTTAConfig
    from planner.grasp_models.dgtr_train import DSMTConfig, DSMTTrainer
    from planner.grasp_models.inference import GraspGenerator

    repo = Path(__file__).resolve().parents[1]
    shards = load_split(repo / "data" / "grasps", "leap", "train")[:1]
    trainer = DSMTTrainer(DSMTConfig(preset="tiny", out=str(tmp_path / "run"), targets=4), shards,
                          ObjectClouds(load_object_set(), points=128))
    path = trainer.checkpoint()
    generator = GraspGenerator.from_checkpoint(path, refine=ABTTAConfig(iterations=2), model="dgtr")
    assert not generator.conditioned and generator.points == 512
    cloud = surface_points(named_object("cylinder"), 600, seed=0)[0]
    grasps = generator.generate(cloud, "leap", 20, seed=3)
    assert grasps.joints.shape == (20, 16) and grasps.wrist_pose.shape == (20, 4, 4)
    assert grasps.link_poses.shape[0] == 20 and (grasps.ik_error == 0).all()
    limits = trainer.hand.kinematics
    assert (grasps.joints >= limits.lower.numpy() - 1e-6).all() and (grasps.joints <= limits.upper.numpy() + 1e-6).all()
    again = generator.generate(cloud, "leap", 20, seed=3)
    np.testing.assert_allclose(again.wrist_pose, grasps.wrist_pose)  # the seed picks the passes' subsets
    with pytest.raises(ValueError, match="not conditioned"):
        generator.generate(cloud, "leap", 4, condition=grasps.link_poses[0])
    with pytest.raises(ValueError, match="knows hands"):
        generator.generate(cloud, "allegro", 4)
    with pytest.raises(ValueError, match="holds a dgtr model, not tro"):
        GraspGenerator.from_checkpoint(path, model="tro")
    from deploy.cli import main

    out = tmp_path / "grasps"
    assert main(["grasp", "--model", "dgtr", "--checkpoint", str(path), "--object", "cylinder", "-n", "4",
                 "--no-refine", "--out", str(out)]) == 0
    assert "4 leap grasps for cylinder" in capsys.readouterr().out
    assert len(json.loads((out / "grasps.json").read_text())["grasps"]) == 4
    assert main(["grasp", "--model", "tro", "--checkpoint", str(path), "--object", "cylinder"]) == 2
    assert "holds a dgtr model, not tro" in capsys.readouterr().err


def test_an_unconditioned_model_is_steered_to_the_approach_by_selection():
    """DGTR takes no condition: the generator proposes `oversample` x `count` grasps and keeps those whose
    palm is nearest the given palms; the grasp node does so with its approaches at the tracked object."""
    from core.messages import ObjectTrack
    from core.object_set import named_object
    from core.objects import surface_points
    from planner.grasp_models import SHIPPED_CHECKPOINTS
    from planner.grasp_models.inference import GraspGenerator, palm_angles
    from planner.nodes.grasping import GraspModelNode, GraspModelParams
    from tests.helpers import Collector

    checkpoint = SHIPPED_CHECKPOINTS["dgtr"]["leap"]
    generator = GraspGenerator.from_checkpoint(checkpoint, refine=None)
    hand = generator.hands["leap"]
    palm = hand.link_names.index(hand.kinematics.assembly.palm_link)
    cloud = surface_points(named_object("cylinder"), 512, seed=0)[0]
    every = generator.generate(cloud, "leap", 64, seed=5)
    preferred = every.link_poses[[7]][:, palm]
    kept = generator.generate(cloud, "leap", 16, seed=5, palms=preferred, oversample=4)

    def angles(grasps):
        return palm_angles(torch.as_tensor(grasps.link_poses[:, palm, :3, :3], dtype=torch.float64),
                           torch.as_tensor(preferred[:, :3, :3], dtype=torch.float64)).numpy()

    assert len(kept.joints) == 16
    np.testing.assert_allclose(np.sort(angles(kept)), np.sort(angles(every))[:16], atol=5e-4)  # the nearest 16 of 64 (arccos near 0: float32 link poses)
    assert angles(kept)[0] < 2e-3  # the preferred grasp itself is among them (float32 poses: arccos resolves ~1e-3 rad near 0)
    with pytest.raises(ValueError, match="needs palms"):
        generator.generate(cloud, "leap", 4, oversample=2)

    io = Collector()
    node = GraspModelNode(GraspModelParams(model="dgtr", count=4), io)
    node.start()
    object_pose = np.eye(4)
    object_pose[:3, 3] = [0.45, 0.0, 0.08]
    node.on_message("track", ObjectTrack(3, "link_base", "tracking", "", object_pose, cloud))
    (port, candidates), = io.out
    assert port == "grasps" and candidates.joints.shape == (4, 16)
    approach = node.approach_palm_poses(object_pose)[:, :3, :3]
    to_approach = palm_angles(torch.as_tensor(candidates.link_poses[:, palm, :3, :3], dtype=torch.float64),
                              torch.as_tensor(approach, dtype=torch.float64))
    typical = palm_angles(torch.as_tensor(every.link_poses[:, palm, :3, :3], dtype=torch.float64),
                          torch.as_tensor(approach, dtype=torch.float64))
    assert to_approach.max() < typical.median()  # steered: nearer the approach than a typical proposal
