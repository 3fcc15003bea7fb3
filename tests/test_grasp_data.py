import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from core.object_set import load_object_set
from core.object_set import named_object
from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from deploy.cli import main
from planner.grasp_data.dataset import DatasetError, ObjectGrasps, list_shards, load_split
from planner.grasp_data.loader import GraspDataset, visible_points
from planner.grasp_data.object_field import ObjectField
from planner.grasp_data.pipeline import generate
from planner.grasp_data.robust_labels import load_robust_labels
from planner.grasp_data.synthesis import GraspSynthesizer, SynthesisConfig, net_wrench_energy
from sim_twin.evaluate import RefiningValidator
from sim_twin.harness import Grasp, RobustConfig, RobustHarness

SMALL = SynthesisConfig(batch=6, iterations=60)


@pytest.fixture(scope="module")
def hand():
    return HandModel(load_assembly("leap"))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, hand):
    """A real (tiny) run of the pipeline: two train objects, harness-validated."""
    root = tmp_path_factory.mktemp("grasps")
    objects = load_object_set()
    ids = [r.id for r in objects.recipes("train") if r.family in ("sphere", "box")][:2]
    reports = generate(hand, "leap", objects, ids, RefiningValidator("leap"), root, SMALL)
    return root, ids, reports


def test_energy_decreases_and_hands_start_facing_the_object(hand):
    shape = named_object("sphere")
    synth = GraspSynthesizer(hand, replace(SMALL, batch=8))
    t, r6, q, contacts = synth.initial_state(shape, np.random.default_rng(0))
    field = ObjectField(shape)
    points = torch.zeros(1, 1, 3)
    e0, terms0, wrist = synth.energy(t, r6, q, contacts, field, points, -shape.half_height())
    palm = hand.link_poses(q, wrist)[:, synth.palm_index]
    normal = (palm[:, :3, :3] @ synth.palm_normal[:, None]).squeeze(-1)
    face = (palm[:, :3, :3] @ synth._palm_face_offset()[:, None]).squeeze(-1) + palm[:, :3, 3]
    towards = -face / face.norm(dim=-1, keepdim=True)
    assert ((normal * towards).sum(-1) > np.cos(np.radians(31))).all()  # palm towards the object, 30 deg jitter
    assert (face[:, 2] >= -1e-6).all()  # upper hemisphere of the resting pose
    result = synth.synthesize(shape)
    assert result.energy.median() < e0.median() / 2
    assert result.terms["dis"].median() < terms0["dis"].median()


def test_force_closure_energy_is_zero_for_a_balanced_grip(hand):
    """Four contacts at tetrahedron vertices of a sphere, pushing to its centre: no net wrench."""
    shape = named_object("sphere")
    field = ObjectField(shape)
    r = shape.size[0]
    x = torch.tensor([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=torch.float32) / np.sqrt(3) * r
    assert net_wrench_energy(x, field.normals(x)) < 1e-10
    one_sided = x.abs()  # all on one octant: a net push remains
    assert net_wrench_energy(one_sided, field.normals(one_sided)) > 1.0


def test_pipeline_writes_resumable_consistent_shards(dataset, hand):
    root, ids, reports = dataset
    assert [r.object_id for r in reports] == ids and not any(r.skipped for r in reports)
    shards = load_split(root, "leap", "train")
    assert {s.object_id for s in shards} == set(ids)
    total = sum(len(s) for s in shards)
    assert total > 0, "no candidate passed the harness"
    for s in shards:
        assert s.candidates == SMALL.batch and len(s) <= s.candidates
        if len(s):
            poses = hand.link_poses(torch.as_tensor(s.joints), torch.as_tensor(s.wrist_pose)).numpy()
            assert np.allclose(poses, s.link_poses, atol=1e-4)
            assert (s.penetration < 0.005).all() and (np.abs(s.displacement) < 0.02).all()
    again = generate(hand, "leap", load_object_set(), ids, RefiningValidator("leap"), root, SMALL)
    assert all(r.skipped for r in again)


def test_corrupt_or_foreign_shards_are_clear_errors(dataset, tmp_path):
    root, _, _ = dataset
    path = list_shards(root, "leap")[0]
    broken = tmp_path / "broken.npz"
    broken.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DatasetError, match="unreadable shard"):
        ObjectGrasps.load(broken)
    data = dict(np.load(path))
    data["format_version"] = np.array(99)
    other = tmp_path / "other.npz"
    np.savez(other, **data)
    with pytest.raises(DatasetError, match="format version 99"):
        ObjectGrasps.load(other)


def test_loader_gives_full_and_partial_clouds(dataset):
    root, _, _ = dataset
    full = GraspDataset(root, "leap", "train", points=256)
    partial = GraspDataset(root, "leap", "train", points=256, partial=True)
    a, b = full[0], partial[0]
    assert a.object_points.shape == b.object_points.shape == (256, 3)
    assert np.array_equal(partial[0].object_points, b.object_points)  # deterministic per index
    dense = full.clouds.dense_cloud(a.object_id)
    seen = visible_points(dense, np.array([0.0, 0.0, 0.5]))
    assert 0.2 * len(dense) < len(seen) < 0.8 * len(dense)  # one side of the object
    top = dense[seen]
    assert top[:, 2].mean() > dense[:, 2].mean()  # seen from above: the upper part


def test_a_limited_loader_keeps_nested_seeded_subsets(dataset):
    root, _, _ = dataset
    every = GraspDataset(root, "leap", "train", points=64)
    small, larger = (GraspDataset(root, "leap", "train", points=64, limit=n) for n in (2, len(every) - 1))
    assert len(small) == 2 and len(larger) == len(every) - 1
    assert set(small._index) <= set(larger._index) <= set(every._index)  # the curve's sets are nested
    assert small._index == GraspDataset(root, "leap", "train", points=64, limit=2)._index  # seeded
    with pytest.raises(ValueError, match=f"limit: {len(every) + 1} grasps asked for"):
        GraspDataset(root, "leap", "train", points=64, limit=len(every) + 1)


def test_robust_labels_filter_the_training_grasps_and_stale_labels_are_refused(dataset, tmp_path, capsys):
    """`deploy data robust` labels each grasp with the twin's robust verdict (resumable); the loader's
    robust_only keeps the robust ones; a shard without labels, or changed since, is a clear error."""
    root, _, _ = dataset
    for path in list_shards(root, "leap", "train"):
        (tmp_path / "leap" / "train").mkdir(parents=True, exist_ok=True)
        shutil.copy(path, tmp_path / "leap" / "train" / path.name)
    with pytest.raises(DatasetError, match="deploy data robust"):
        GraspDataset(tmp_path, "leap", "train", points=64, robust_only=True)
    with pytest.raises(SystemExit):  # a verdict of no trials would pass every grasp
        main(["data", "robust", str(tmp_path), "--trials", "0"])
    assert "need at least 1" in capsys.readouterr().err
    assert main(["data", "robust", str(tmp_path), "--trials", "1"]) == 0
    assert "2 shards labelled, 0 already were" in capsys.readouterr().out
    paths = list_shards(tmp_path, "leap", "train")
    shards = [ObjectGrasps.load(p) for p in paths]
    labels = [load_robust_labels(p, len(s)) for p, s in zip(paths, shards)]
    harness = RobustHarness(load_assembly("leap"), config=RobustConfig(trials=1))
    first = shards[0]
    verdict = harness.evaluate(Grasp(first.object_id, first.wrist_pose[0], dict(zip(first.joint_names, map(float, first.joints[0])))), 0)
    assert (labels[0].robust[0], labels[0].passed[0], labels[0].trials) == (verdict.robust, verdict.passed, 1)
    robust = int(sum(lab.robust.sum() for lab in labels))
    if robust:
        kept = GraspDataset(tmp_path, "leap", "train", points=64, robust_only=True)
        assert len(kept) == robust
        assert all(labels[s].robust[g] for s, g in kept._index)
    assert main(["data", "robust", str(tmp_path), "--trials", "1"]) == 0
    assert "0 shards labelled, 2 already were" in capsys.readouterr().out
    assert main(["data", "info", str(tmp_path), "--png", str(tmp_path / "hist.png")]) == 0
    assert f"train: {robust} of {sum(len(s) for s in shards)} labelled grasps" in capsys.readouterr().out
    paths[0].write_bytes(paths[1].read_bytes())  # another shard's grasps under the labelled name
    with pytest.raises(DatasetError, match="sha256 changed"):
        load_robust_labels(paths[0], len(ObjectGrasps.load(paths[0])))


def test_data_info_prints_tables_and_writes_png(dataset, capsys, tmp_path):
    root, _, _ = dataset
    png = tmp_path / "hist.png"
    assert main(["data", "info", str(root), "--hand", "leap", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "hand leap" in out and "train" in out and "joint std" in out and "delta_q" in out
    assert png.stat().st_size > 1000
    assert main(["data", "info", str(tmp_path / "none")]) == 2


def test_ray_backend_makes_the_same_shards_as_a_local_run(dataset, tmp_path, monkeypatch):
    """One Ray task per object on a local Ray instance; seeds are per object, so the shards equal the local
    run's; a second run finds them done."""
    ray = pytest.importorskip("ray")
    from planner.grasp_data.ray_backend import generate_on_ray

    monkeypatch.setenv("RAY_worker_niceness", "0")  # Ray nices its workers to 15: starved on a busy 2-core machine

    root, ids, _ = dataset
    options = dict(num_cpus=2, include_dashboard=False, log_to_driver=False)
    reports = generate_on_ray("leap", ids, RefiningValidator, tmp_path, SMALL, init_options=options)
    assert sorted(r.object_id for r in reports) == sorted(ids) and not any(r.skipped or r.error for r in reports)
    local = {s.object_id: s for s in load_split(root, "leap", "train")}
    for shard in load_split(tmp_path, "leap", "train"):
        assert len(shard) == len(local[shard.object_id])
        assert np.allclose(shard.joints, local[shard.object_id].joints, atol=1e-5)
    assert not ray.is_initialized()
    again = generate_on_ray("leap", ids, RefiningValidator, tmp_path, SMALL, init_options=options)
    assert all(r.skipped for r in again)


def test_the_committed_robust_labels_match_their_shards():
    """Every label file in the repository's dataset names its shard's current content and grasp count."""
    from pathlib import Path

    from planner.grasp_data.robust_labels import labels_path

    root = Path(__file__).resolve().parents[1] / "data" / "grasps"
    labelled = [p for p in list_shards(root, "leap", "train") if labels_path(p).is_file()]
    assert labelled, "no committed robust labels"
    for path in labelled:
        labels = load_robust_labels(path, len(ObjectGrasps.load(path)))
        assert labels.trials == 4 and (labels.passed <= labels.trials).all()
        assert not (labels.robust & (labels.passed < labels.trials)).any()  # robust: every trial held
