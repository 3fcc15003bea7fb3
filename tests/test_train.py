"""T(R,O) training loop on a small synthetic dataset (real object set, FK-made link poses)."""

import json

import os

import numpy as np
import pytest
import torch
import yaml

from core.object_set import load_object_set
from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from core.robots.kinematics import pose_matrix
from deploy.cli import main
from planner.grasp_data.dataset import ObjectGrasps
from planner.grasp_models.sampling import TROSampler
from planner.grasp_models.train import TrainConfig, Trainer
from planner.grasp_models.weights import build_model, load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def synthetic_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    hand = HandModel(load_assembly("leap"))
    objects = load_object_set()
    for k, recipe in enumerate([r for r in objects.recipes("train") if r.family in ("box", "sphere")][:2]):
        g = torch.Generator().manual_seed(k)
        q = hand.kinematics.random_joints(6, g)
        wrist = pose_matrix(torch.randn(6, 3, generator=g) * 0.02 + torch.tensor([0.1, 0, 0]), torch.randn(6, 3, generator=g))
        poses = hand.link_poses(q, wrist).numpy()
        ObjectGrasps(hand="leap", object_id=recipe.id, split="train", family=recipe.family, object_params=recipe.params,
                     table_z=-0.05, joint_names=hand.joint_names, link_names=hand.link_names,
                     wrist_pose=wrist.numpy(), joints=q.numpy(), link_poses=poses, q1=np.zeros(6), penetration=np.zeros(6),
                     squeeze_drift=np.zeros(6), displacement=np.zeros((6, 6)), candidates=6, seconds=1.0,
                     config={}).save(root)
    return root


def test_trains_checkpoints_resumes_and_samples(synthetic_dataset, tmp_path):
    config = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=2, batch_size=4, points=128,
                         out=str(tmp_path / "run"), validate_every=2)
    calls = []

    def validation(generator):  # a real generator over the model being trained
        grasps = generator.generate(np.random.default_rng(0).normal(0, 0.03, (128, 3)), "leap", 2)
        calls.append(generator.proposer.model is trainer.model)
        # a checkout replacing the log mid-run (same rows, a new file): the rows after it must land in it
        log = tmp_path / "run" / "log.csv"
        replaced = log.with_suffix(".replaced")
        replaced.write_text(log.read_text())
        os.replace(replaced, log)
        return {"leap_ik_error_mm": float(grasps.ik_error.mean() * 1e3)}

    trainer = Trainer(config, validation)
    path = trainer.run()
    assert trainer.epoch == 2 and trainer.step == 6  # 12 grasps / batch 4, two epochs
    log = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert len(log) == 3 and all(np.isfinite(float(row.split(",")[2])) for row in log[1:])
    assert calls == [True] and "leap_ik_error_mm" in log[2]  # validated once, at epoch 2
    # resume: a longer run continues from epoch 2 instead of starting over
    resumed = Trainer(TrainConfig(**{**config.__dict__, "epochs": 3, "validate_every": 0}))
    assert resumed.epoch == 2
    resumed.run()
    assert resumed.epoch == 3 and resumed.step == 9
    model, hands, meta = load_checkpoint(path)
    assert meta["hands"] == ["leap"] and meta["epoch"] == 3 and meta["dataset_version"] == 1
    cloud = torch.randn(2, 128, 3) * 0.03
    poses = TROSampler(model)(model.object_nodes(cloud), "leap", torch.Generator().manual_seed(0))
    assert poses.shape == (2, 17, 4, 4) and torch.isfinite(poses).all()


def test_writes_the_weight_average_resumes_raw_weights_and_keeps_the_best_epoch(synthetic_dataset, tmp_path):
    from safetensors import safe_open
    from safetensors.torch import load_file

    scores = iter([0.5, 0.75, 0.25])
    config = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=3, batch_size=4, points=128,
                         out=str(tmp_path / "run"), validate_every=1, ema_decay=0.9)
    trainer = Trainer(config, lambda generator: {"leap_success": next(scores)})
    last = trainer.run()
    written, raw = load_file(str(last)), trainer.denoiser.state_dict()
    floats = [k for k, v in raw.items() if v.is_floating_point()]
    assert any(not torch.equal(written[k], raw[k]) for k in floats)  # the average, not the last step's weights
    assert all(torch.equal(written[k], trainer.average.average[k]) for k in raw)
    with safe_open(str(tmp_path / "run" / "best.safetensors"), framework="pt") as f:
        best = f.metadata()
    assert json.loads(best["epoch"]) == 2 and json.loads(best["validation"]) == {"leap_success": 0.75}
    assert json.loads(best["weights"]) == "average"
    resumed = Trainer(TrainConfig(**{**config.__dict__, "epochs": 4, "validate_every": 0}))
    assert all(torch.equal(resumed.denoiser.state_dict()[k], raw[k]) for k in raw)  # training goes on from the raw weights
    assert all(torch.equal(resumed.average.average[k], written[k]) for k in raw)
    assert resumed.best_validation == 0.75 and resumed.average.updates == trainer.average.updates == 9
    # without an average the raw weights are written, as before it existed
    plain = Trainer(TrainConfig(**{**config.__dict__, "out": str(tmp_path / "plain"), "epochs": 1,
                                   "validate_every": 0, "ema_decay": 0.0}))
    written = load_file(str(plain.run()))
    assert plain.average is None and all(torch.equal(written[k], v) for k, v in plain.denoiser.state_dict().items())
    with pytest.raises(ValueError, match="ema_decay must be in"):
        Trainer(TrainConfig(**{**config.__dict__, "out": str(tmp_path / "bad"), "ema_decay": 1.5}))


def test_robust_validation_selects_the_best_epoch_by_the_robust_verdict(synthetic_dataset, tmp_path):
    from safetensors import safe_open

    # the plain harness rises every epoch; the robust verdict peaks at epoch 1
    scores = iter([{"leap_success": 0.5, "leap_robust": 0.4}, {"leap_success": 0.8, "leap_robust": 0.2},
                   {"leap_success": 0.9, "leap_robust": 0.3}])
    config = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=3, batch_size=4, points=128,
                         out=str(tmp_path / "run"), validate_every=1, validation_robust_trials=2)
    trainer = Trainer(config, lambda generator: next(scores))
    trainer.run()
    with safe_open(str(tmp_path / "run" / "best.safetensors"), framework="pt") as f:
        assert json.loads(f.metadata()["epoch"]) == 1
    assert trainer.best_validation == 0.4


def test_init_from_starts_a_new_run_from_trained_weights(synthetic_dataset, tmp_path):
    base = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=4, points=128,
                       out=str(tmp_path / "first"), validate_every=0)
    first = Trainer(base)
    trained = first.run()
    grown = Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / "grown"), "init_from": str(trained)}))
    assert grown.epoch == 0 and grown.step == 0  # a new run ...
    from safetensors.torch import load_file

    for name, value in load_file(str(trained)).items():  # ... from the trained (written: averaged) weights
        assert torch.equal(grown.denoiser.state_dict()[name], value), name
    with pytest.raises(ValueError, match="'tiny' model; this run trains 'cpu'"):
        Trainer(TrainConfig(**{**base.__dict__, "preset": "cpu", "out": str(tmp_path / "x"), "init_from": str(trained)}))
    with pytest.raises(FileNotFoundError, match="init_from: no checkpoint"):
        Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / "y"), "init_from": str(tmp_path / "none")}))


def test_init_from_a_shallower_model_grows_it_in_depth(synthetic_dataset, tmp_path):
    """A "cpu_deep" run from a "cpu" checkpoint: the trained layers and the head's reading of them are the
    checkpoint's, the added layers start as zero residuals; a model of another width is refused."""
    shallow, _ = build_model("cpu", ["leap"])
    path = save_checkpoint(shallow.denoiser, tmp_path / "cpu.safetensors", {"preset": "cpu", "hands": ["leap"]})
    base = TrainConfig(dataset=str(synthetic_dataset), preset="cpu_deep", epochs=1, batch_size=4, points=128,
                       out=str(tmp_path / "deep"), validate_every=0, init_from=str(path))
    deep = Trainer(base).denoiser.state_dict()
    trained = shallow.denoiser.state_dict()
    assert torch.equal(deep["layers.3.robot_robot.q.weight"], trained["layers.3.robot_robot.q.weight"])
    assert torch.equal(deep["head.0.weight"][:, :4 * 128], trained["head.0.weight"])
    assert (deep["head.0.weight"][:, 4 * 128:] == 0).all() and (deep["layers.5.object_robot.node_mlp.2.weight"] == 0).all()
    with pytest.raises(ValueError, match="grows only into a deeper one of the same width"):
        Trainer(TrainConfig(**{**base.__dict__, "preset": "paper", "out": str(tmp_path / "wide")}))


def test_the_configs_timestep_draw_is_the_one_the_loss_trains_on(synthetic_dataset, tmp_path):
    """Same seed, same batches: only the steps the batch is noised to differ, so the logged losses do too (with
    the draw unwired they would be bit-identical); a share outside [0, 1] is refused before training."""
    base = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=4, points=128,
                       validate_every=0)

    def first_loss(name: str, **draw) -> float:
        Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / name), **draw})).run()
        return float((tmp_path / name / "log.csv").read_text().splitlines()[1].split(",")[2])

    uniform, again = first_loss("uniform"), first_loss("again")
    assert uniform == again  # the run is deterministic, so a difference below is the draw's
    assert first_loss("clean", low_noise_share=1.0, low_noise_below=1) != uniform  # every sample at t = 0
    with pytest.raises(ValueError, match="low_share"):
        Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / "bad"), "low_noise_share": 1.5}))


def test_the_penetration_term_counts_the_links_the_config_leaves_it(synthetic_dataset, tmp_path):
    """Same seed, same batches: with every link exempt the term adds nothing (the loss is Eq. 15's to the bit),
    with none it adds depth; a link no hand has is refused before training."""
    base = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=4, points=128,
                       validate_every=0, penetration_weight=10.0, penetration_margin=0.0)
    links = HandModel(load_assembly("leap")).link_names

    def first_loss(name: str, **change) -> float:
        Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / name), **change})).run()
        return float((tmp_path / name / "log.csv").read_text().splitlines()[1].split(",")[2])

    eq15 = first_loss("eq15", penetration_weight=0.0)
    assert first_loss("exempt", penetration_exempt=list(links)) == eq15
    assert first_loss("counted") > eq15
    with pytest.raises(ValueError, match="no link"):
        Trainer(TrainConfig(**{**base.__dict__, "out": str(tmp_path / "bad"), "penetration_exempt": ["fingertip_9"]}))


def test_cli_reports_bad_configs(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"preset": "cpu", "epochs": "many"}))
    assert main(["train", "grasp", "--config", str(bad)]) == 2
    assert "epochs: expected an integer" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "none.safetensors")


def test_deploy_grasp_writes_grasps_and_a_picture(synthetic_dataset, tmp_path, capsys):
    config = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=6, points=128,
                         out=str(tmp_path / "run"))
    checkpoint = Trainer(config).run()
    out = tmp_path / "grasps"
    assert main(["grasp", "--hand", "leap", "--object", "cylinder", "-n", "4", "--checkpoint", str(checkpoint),
                 "--out", str(out)]) == 0
    assert "4 leap grasps for cylinder" in capsys.readouterr().out
    grasps = json.loads((out / "grasps.json").read_text())["grasps"]
    assert len(grasps) == 4 and set(grasps[0]["joints"]) == {str(i) for i in range(16)}
    assert (out / "grasps.png").stat().st_size > 1000
    assert main(["grasp", "--object", "cylinder", "--checkpoint", str(tmp_path / "missing.safetensors")]) == 2
    assert "train one with" in capsys.readouterr().err


def test_harness_validation_judges_generated_grasps(synthetic_dataset, tmp_path):
    from planner.grasp_models.inference import GraspGenerator, TROProposer
    from sim_twin.evaluate import HarnessValidation

    config = TrainConfig(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=6, points=128,
                         out=str(tmp_path / "run"), validate_every=0)
    trainer = Trainer(config)
    metrics = HarnessValidation(["leap"], objects=1, grasps_per_object=2)(
        GraspGenerator(TROProposer(trainer.model, trainer.hand_models), trainer.hand_models))
    assert set(metrics) == {"leap_success", "leap_penetration_mm"}
    assert 0.0 <= metrics["leap_success"] <= 1.0 and metrics["leap_penetration_mm"] >= 0.0
    # two seeds pool the grasps each seed alone validates (every verdict depends on its grasp alone)
    generator = GraspGenerator(TROProposer(trainer.model, trainer.hand_models), trainer.hand_models, refine=None)
    single = [HarnessValidation(["leap"], 1, 2, seed=s)(generator) for s in (3, 4)]
    pooled = HarnessValidation(["leap"], 1, 2, seed=3, seeds=2)(generator)
    for key in pooled:
        assert pooled[key] == pytest.approx(np.mean([m[key] for m in single]))
    with pytest.raises(ValueError, match="validation seeds: 0"):
        HarnessValidation(["leap"], 1, 2, seeds=0)
    # the robust verdict beside the plain one: the same grasps, judged in two processes
    robust = HarnessValidation(["leap"], 1, 2, seed=3, robust_trials=1, workers=2)(generator)
    assert robust["leap_success"] == single[0]["leap_success"] and 0.0 <= robust["leap_robust"] <= 1.0
    with pytest.raises(ValueError, match="robust trials: -1"):
        HarnessValidation(["leap"], 1, 2, robust_trials=-1)


@pytest.mark.slow
def test_torchrun_two_ranks_train_in_step(synthetic_dataset, tmp_path):
    """DistributedDataParallel on CPU (gloo): two ranks, one checkpoint, same as one step per batch."""
    import subprocess
    import sys

    config = tmp_path / "ddp.yaml"
    config.write_text(yaml.safe_dump(dict(dataset=str(synthetic_dataset), preset="tiny", epochs=1, batch_size=4,
                                          points=64, validate_every=0, out=str(tmp_path / "ddp"))))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port", "29517",
           "-m", "deploy.cli", "train", "grasp", "--config", str(config)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    _, _, meta = load_checkpoint(tmp_path / "ddp" / "last.safetensors")
    assert meta["epoch"] == 1 and meta["step"] == 3  # 12 grasps / batch 4, each batch split over 2 ranks
