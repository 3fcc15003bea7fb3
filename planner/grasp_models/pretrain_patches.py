"""Pretraining the patch VQ-VAE on the object set's train objects (`deploy train patches`):
whole clouds and single camera views, turned about z at random, at the graph's
patch centres. Resumable (weights + trainer state), CSV log, progress bar.
"""

from __future__ import annotations

import csv
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from tqdm import tqdm

from core.object_set import load_object_set
from planner.grasp_data.loader import ObjectClouds
from planner.grasp_models.patch_vqvae import PatchVQVAE, PatchVQVAEConfig, save_patch_vqvae
from planner.grasp_models.tro_graph import object_nodes
from planner.grasp_models.tro_model import TROConfig


@dataclass(frozen=True)
class PatchPretrainConfig:
    split: str = "train"
    epochs: int = 20
    batches_per_epoch: int = 50
    batch_size: int = 16
    learning_rate: float = 1e-3
    partial_fraction: float = 0.5
    point_jitter: float = 0.002  # m
    seed: int = 0
    out: str = "runs/patch_vqvae"


class PatchPretrainer:
    def __init__(self, config: PatchPretrainConfig):
        self.config = config
        self.out = Path(config.out)
        graph = TROConfig()
        self.patches, self.neighbours = graph.patches, graph.neighbours
        torch.manual_seed(config.seed)
        self.model = PatchVQVAE(PatchVQVAEConfig(decoded_points=graph.neighbours))
        objects = load_object_set()
        self.ids = [r.id for r in objects.recipes(config.split)]
        self.clouds = ObjectClouds(objects, graph.points, config.seed)
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate)
        self.epoch = 0
        self.rng = np.random.default_rng(config.seed)
        state = self.out / "trainer_state.pt"
        if state.is_file():
            saved = torch.load(state, weights_only=True)  # tensors and plain data only: a shared state file runs no code
            self.model.load_state_dict(load_file(str(self.out / "last.safetensors")))
            self.optimiser.load_state_dict(saved["optimiser"])
            self.epoch = saved["epoch"]
            self.rng = np.random.default_rng((config.seed, self.epoch))

    def batch(self) -> torch.Tensor:
        cfg, rng = self.config, self.rng
        clouds = []
        for object_id in rng.choice(self.ids, cfg.batch_size):
            points = self.clouds.sample(str(object_id), rng, partial=rng.uniform() < cfg.partial_fraction)
            yaw = rng.uniform(0, 2 * np.pi)  # objects rest upright on the table: any turn about z
            c, s = np.cos(yaw), np.sin(yaw)
            points = points @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
            clouds.append(points + rng.normal(0, cfg.point_jitter, points.shape))
        return torch.as_tensor(np.stack(clouds), dtype=torch.float32)

    def run(self) -> Path:
        cfg = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        log = self.out / "log.csv"
        new = not log.is_file()
        with log.open("a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(["epoch", "loss", "chamfer", "vq", "codes_used", "seconds"])
            while self.epoch < cfg.epochs:
                start, rows = time.monotonic(), []
                self.model.train()
                for _ in tqdm(range(cfg.batches_per_epoch), desc=f"patch VQ-VAE epoch {self.epoch}", leave=False):
                    clouds = self.batch()
                    loss, info = self.model.loss(object_nodes(clouds, self.patches, self.neighbours), clouds)
                    self.optimiser.zero_grad()
                    loss.backward()
                    self.optimiser.step()
                    rows.append([loss.item(), info["chamfer"], info["vq"], info["codes_used"]])
                self.epoch += 1
                mean = np.mean(rows, axis=0)
                writer.writerow([self.epoch, *(f"{v:.6f}" for v in mean), f"{time.monotonic() - start:.1f}"])
                f.flush()
                save_patch_vqvae(self.model, self.out / "last.safetensors", dict(epoch=self.epoch, train=asdict(cfg)))
                torch.save(dict(optimiser=self.optimiser.state_dict(), epoch=self.epoch), self.out / "trainer_state.pt")
        return self.out / "last.safetensors"
