"""The patch VQ-VAE behind T(R,O)'s object tokens: quantisation, training signal, pretraining, and a
grasp model that reads its frozen tokens."""

import numpy as np
import pytest
import torch
import yaml

from deploy.cli import main
from planner.grasp_models.patch_vqvae import PatchVQVAE, PatchVQVAEConfig, load_patch_vqvae, save_patch_vqvae
from planner.grasp_models.sampling import TROSampler
from planner.grasp_models.tro_graph import object_nodes
from tests.helpers import random_grasps

SMALL = PatchVQVAEConfig(levels=(64, 32), neighbours=8, codebook_size=32, dead_after=2)


def _clouds(batch=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 256, 3, generator=g) * torch.tensor([0.04, 0.03, 0.05])


def test_tokens_are_codewords_and_gradients_pass_straight_through():
    torch.manual_seed(0)
    model = PatchVQVAE(SMALL)
    clouds = _clouds()
    nodes = object_nodes(clouds, 25, 32)
    z = model.encode(nodes, clouds)
    assert z.shape == (2, 25, 64)
    q, index = model.quantise(z)
    assert index.shape == (2, 25, 4) and int(index.max()) < SMALL.codebook_size
    assert torch.allclose(q.view(-1, 16), model.codebook[index.flatten()], atol=1e-6)  # every 16-d code a codeword
    loss, info = model.loss(nodes, clouds)
    loss.backward()
    assert model.sa[0].net[0].weight.grad.abs().sum() > 0  # the decoder's loss reaches the encoder
    assert model.codebook.grad.abs().sum() > 0 and np.isfinite(info["chamfer"])


def test_dead_codewords_restart_on_encoder_outputs():
    torch.manual_seed(0)
    model = PatchVQVAE(SMALL)
    with torch.no_grad():
        model.codebook.data[1:] += 100.0  # all but codeword 0 far away: never picked
    clouds = _clouds()
    nodes = object_nodes(clouds, 25, 32)
    for _ in range(SMALL.dead_after + 2):
        model.loss(nodes, clouds)
    z = model.encode(nodes, clouds).detach().reshape(-1, 16)
    assert model.codebook.detach()[1:].norm(dim=-1).max() < z.norm(dim=-1).max() + 1.0  # moved onto the data
    assert model.quantise(z.view(2, 25, 64))[1].unique().numel() > 1


def test_pretraining_lowers_the_chamfer_and_resumes(tmp_path):
    config = tmp_path / "vq.yaml"
    out = tmp_path / "run"
    config.write_text(yaml.safe_dump({"epochs": 3, "batches_per_epoch": 4, "batch_size": 4, "out": str(out)}))
    assert main(["train", "patches", "--config", str(config)]) == 0
    rows = (out / "log.csv").read_text().splitlines()[1:]
    chamfer = [float(r.split(",")[2]) for r in rows]
    assert len(chamfer) == 3 and chamfer[-1] < chamfer[0]
    config.write_text(yaml.safe_dump({"epochs": 4, "batches_per_epoch": 4, "batch_size": 4, "out": str(out)}))
    assert main(["train", "patches", "--config", str(config)]) == 0
    assert [r.split(",")[0] for r in (out / "log.csv").read_text().splitlines()[1:]] == ["1", "2", "3", "4"]
    frozen = load_patch_vqvae(out / "last.safetensors")
    assert not frozen.training and not any(p.requires_grad for p in frozen.parameters())
    with pytest.raises(FileNotFoundError, match="deploy train patches"):
        load_patch_vqvae(tmp_path / "missing.safetensors")


def test_grasp_model_on_frozen_tokens_trains_the_denoiser_only_and_round_trips(tmp_path):
    from planner.grasp_models.weights import build_model, load_checkpoint, save_checkpoint

    torch.manual_seed(0)
    vqvae = load_patch_vqvae(save_patch_vqvae(PatchVQVAE(PatchVQVAEConfig(levels=(64, 32), neighbours=8)),
                                              tmp_path / "vq.safetensors", {}))
    model, hands = build_model("tiny", ["leap"], vqvae)
    assert model.denoiser.patch_encoder is None
    cloud, poses = random_grasps(hands["leap"], 2, 0)
    model.train()
    assert not model.patch_vqvae.training  # frozen, whatever mode the grasp model is in
    nodes = model.object_nodes(cloud)
    assert nodes.features.shape == (2, 25, 64)
    model.loss(nodes, poses, "leap").backward()
    assert all(p.grad is None for p in model.patch_vqvae.parameters())
    assert any(p.grad is not None for p in model.denoiser.parameters())
    path = save_checkpoint(model.denoiser, tmp_path / "tro.safetensors", {"preset": "tiny", "hands": ["leap"]},
                           model.patch_vqvae)
    loaded, _, meta = load_checkpoint(path)
    assert meta["patch_vqvae"]["levels"] == [64, 32]
    model.eval()
    same = [TROSampler(m)(m.object_nodes(cloud), "leap", torch.Generator().manual_seed(3)) for m in (model, loaded)]
    assert torch.allclose(same[0], same[1], atol=1e-5)
