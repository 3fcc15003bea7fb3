"""Training T(R,O) on the project's grasp dataset (`deploy train grasp`).

Single process on the CPU by default; under torchrun (WORLD_SIZE > 1) it runs
DistributedDataParallel, each rank taking its share of every batch (gloo on
CPU, nccl on CUDA) and rank 0 writing logs and checkpoints. Checkpoints are
safetensors (weights, with the model config, hands and dataset version as
metadata) plus a trainer state file (optimiser, epoch, RNG, the raw weights) so that an
interrupted run resumes. The weights written are an exponential moving average of the training
weights (planner/grasp_models/ema.py), what validation judges too; the validation's best epoch is
kept beside the last as best.safetensors.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from tqdm import tqdm

from planner.grasp_data.dataset import FORMAT_VERSION as DATASET_VERSION
from planner.grasp_data.loader import GraspDataset
from planner.grasp_models.ema import WeightAverage
from planner.grasp_models.patch_vqvae import load_patch_vqvae
from planner.grasp_models.schedulers import TimestepDraw
from planner.grasp_models.training_log import append_row
from planner.grasp_models.tro_denoiser import DenoiserConfig, grown_state
from planner.grasp_models.tro_model import PhysicsTerm
from planner.grasp_models.weights import build_model, denoiser_tensors, save_checkpoint


@dataclass(frozen=True)
class TrainConfig:
    dataset: str = "data/grasps"
    hands: list[str] = field(default_factory=lambda: ["leap"])
    preset: str = "cpu"
    epochs: int = 100
    batch_size: int = 32
    learning_rate: float = 1e-3
    lr_decay: float = 0.5
    lr_decay_every: int = 30  # epochs
    points: int = 512
    train_grasps: int = 0
    """Train on this many of each hand's train grasps (a seeded draw over all objects; nested across sizes:
    the learning curve, bench/learning_curve.py); 0: all of them."""
    robust_only: bool = False
    """Train on the grasps that pass the twin's robust verdict only (labels: `deploy data robust`): about half
    of the harness-valid grasps are marginal, and a model learns what it is shown."""
    penetration_weight: float = 0.0
    """Weight of the penetration term beside Eq. 15 (planner/grasp_models/tro_model.py, PhysicsTerm): the
    batch's object points inside the hand at the denoised estimate; 0: Eq. 15 alone, the paper's loss."""
    contact_weight: float = 0.0
    """Weight of PhysicsTerm's contact term: the palmar points that touch the object in the batch's grasp,
    their distance to it at the estimate (with penetration_weight; 0: off)."""
    penetration_margin: float = 0.002
    """Depth (m) the term leaves unpunished: the data's own grasps reach about 2 mm into the jittered clouds
    (contact, which squeezes); the harness fails a grasp at 5 mm."""
    penetration_exempt: list[str] = field(default_factory=list)
    """Links (by name) the penetration term leaves alone, e.g. the fingertips: their few millimetres into the
    object are the grasp's squeeze, and the term over the whole hand backed the thumb off (bench/penetration_links.py)."""
    physics_below: int = 0
    """The physics terms at steps t < this only (PhysicsTerm.below; 0: at every step): the estimate at higher
    noise is a mean of grasps, and every margin tried there backed the fingers off (docs/benchmarks.md)."""
    low_noise_share: float = 0.0
    """Share of each batch noised to a step below `low_noise_below` instead of uniformly over [0, T)
    (planner.grasp_models.schedulers.TimestepDraw): the last DDIM steps set the fingers' millimetres, and the
    model alone fails mostly by penetration; 0: the paper's uniform draw."""
    low_noise_below: int = 200
    partial_fraction: float = 0.5  # share of samples seen as one camera sees them
    point_jitter: float = 0.002  # m
    seed: int = 0
    out: str = "runs/tro"
    device: str = "cpu"
    ema_decay: float = 0.999
    """Per step, of the weight average that is validated and written (0: the raw weights, as the runs
    before it; 0.999 averages over about three epochs of the LEAP set)."""
    validate_every: int = 10  # epochs; 0 = never
    validation_objects: int = 10  # of the val split
    validation_grasps: int = 8  # per object, judged by the twin's harness
    validation_seeds: int = 1
    """Seeds a validation pools (each its own clouds and sampler noise): one seed's 20 x 8 grasps span ~14
    points from seed to seed (bench/model_selection.py), so a run's best epoch is partly the luckiest."""
    validation_robust_trials: int = 0
    """Also judge the validation grasps by the robust verdict under this many perturbations
    (sim_twin.harness.RobustConfig) and keep the epoch that passes it most as best.safetensors (0: the plain
    harness selects). The plain harness rewarded the penetration-trained weights' looser grasps that the twin
    pipeline then knocked off the table; the robust verdict ordered them as the pipeline did. Costs about
    `trials` times the plain validation."""
    validation_workers: int = 1  # processes judging the validation grasps (training waits for them)
    patch_vqvae: str = ""
    """A pretrained patch VQ-VAE (`deploy train patches`) whose frozen tokens are the object patch features,
    as in the paper; empty: the patch encoder is learned end to end (the ablation)."""
    init_from: str = ""
    """A trained checkpoint whose denoiser starts this run (e.g. a LEAP model growing into LEAP + Allegro):
    weights only, same preset, or a shallower one of the same width that the run grows in depth
    (tro_denoiser.grown_state: the deeper model starts as the trained one); epochs, optimiser and schedule
    start from zero. Ignored on resume."""


Validation = Callable[[object], dict[str, float]]
"""(GraspGenerator over the current model) -> metrics, e.g. {"leap_success": 0.8}; injected
by the caller (the twin's harness), so planner/ never imports the simulator."""


class Trainer:
    def __init__(self, config: TrainConfig, validation: Validation | None = None):
        self.config = config
        self.validation = validation
        self.out = Path(config.out)
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1 and not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if config.device.startswith("cuda") else "gloo")
        torch.manual_seed(config.seed)  # identical initial weights on every rank
        vqvae = load_patch_vqvae(Path(config.patch_vqvae)) if config.patch_vqvae else None
        self.model, self.hand_models = build_model(config.preset, config.hands, vqvae)
        self.model.to(config.device)
        self.denoiser = self.model.denoiser
        self.timesteps = TimestepDraw(config.low_noise_share, config.low_noise_below)
        self.penetration_links = self._penetration_links()
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel

            # the model calls its denoiser; the wrapper synchronises gradients
            self.model.denoiser = DistributedDataParallel(self.denoiser)
        self.data = {
            h: (GraspDataset(Path(config.dataset), h, "train", config.points, partial=False, seed=config.seed,
                             limit=config.train_grasps, robust_only=config.robust_only),
                GraspDataset(Path(config.dataset), h, "train", config.points, partial=True, seed=config.seed,
                             limit=config.train_grasps, robust_only=config.robust_only))
            for h in config.hands
        }
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate)
        self.best_validation: float | None = None
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.optimiser, config.lr_decay_every, config.lr_decay)
        self.epoch, self.step = 0, 0
        self.rng = np.random.default_rng(config.seed)  # batch order: the same on every rank
        self.sample_rng = np.random.default_rng((config.seed, self.rank))  # clouds, jitter: per rank
        self.average: WeightAverage | None = None
        self._resume()
        if config.ema_decay and self.average is None:
            self.average = WeightAverage(self.denoiser, config.ema_decay)

    def _penetration_links(self) -> dict[str, torch.Tensor]:
        """hand -> (L,) bool, the links the penetration term counts: all but `penetration_exempt`."""
        exempt = set(self.config.penetration_exempt)
        known = {name for model in self.hand_models.values() for name in model.link_names}
        if exempt - known:
            raise ValueError(f"penetration_exempt: no link {sorted(exempt - known)} in hands {self.config.hands}")
        if not exempt:
            return {}
        return {h: torch.tensor([name not in exempt for name in m.link_names]) for h, m in self.hand_models.items()}

    @property
    def state_path(self) -> Path:
        return self.out / "trainer_state.pt"

    @property
    def best_path(self) -> Path:
        return self.out / "best.safetensors"

    def _resume(self) -> None:
        if not self.state_path.is_file():
            if self.config.init_from:
                self._init_from(Path(self.config.init_from))
            return
        state = torch.load(self.state_path, weights_only=True)  # tensors and plain data only: a shared state file runs no code
        written = denoiser_tensors(load_file(str(self.out / "last.safetensors"), device=self.config.device))
        # last.safetensors holds the average when the run keeps one, the raw weights are in the state; a run
        # from before the average resumes its raw weights from last.safetensors and starts averaging there
        self.denoiser.load_state_dict(state.get("weights", written))
        if self.config.ema_decay:
            self.average = WeightAverage(self.denoiser, self.config.ema_decay)
            if "average" in state:
                self.average.load_state_dict(state["average"])
        self.best_validation = state.get("best_validation")
        self.optimiser.load_state_dict(state["optimiser"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.epoch, self.step = state["epoch"], state["step"]
        self.rng.bit_generator.state = state["rng"]
        self.sample_rng = np.random.default_rng((self.config.seed, self.rank, self.epoch))

    def _init_from(self, path: Path) -> None:
        from safetensors import safe_open

        if not path.is_file():
            raise FileNotFoundError(f"init_from: no checkpoint at {path}")
        with safe_open(str(path), framework="pt") as f:
            preset = json.loads((f.metadata() or {}).get("preset", "null"))
        tensors = denoiser_tensors(load_file(str(path), device=self.config.device))
        if preset == self.config.preset:
            self.denoiser.load_state_dict(tensors)
            return
        source, target = DenoiserConfig.preset(str(preset)), self.denoiser.cfg
        if replace(source, layers=target.layers) != target or source.layers >= target.layers:
            raise ValueError(f"init_from: {path} is a {preset!r} model; this run trains {self.config.preset!r} "
                             "(a model grows only into a deeper one of the same width)")
        self.denoiser.load_state_dict(grown_state(tensors, self.denoiser))

    def _batch(self, hand: str, indices: np.ndarray):
        full, partial = self.data[hand]
        clouds, poses = [], []
        rng = self.sample_rng
        for i in indices:
            source = partial if rng.uniform() < self.config.partial_fraction else full
            sample = source.sample(int(i), rng)
            clouds.append(sample.object_points + rng.normal(0, self.config.point_jitter, sample.object_points.shape))
            poses.append(sample.link_poses)
        device = self.config.device
        return (torch.as_tensor(np.stack(clouds), dtype=torch.float32, device=device),
                torch.as_tensor(np.stack(poses), dtype=torch.float32, device=device))

    def train_epoch(self) -> float:
        self.model.train()
        losses = []
        hands = self.config.hands
        sizes = {h: len(self.data[h][0]) for h in hands}
        order = [(h, i) for h in hands for i in self.rng.permutation(sizes[h])]
        self.rng.shuffle(order)
        size = self.config.batch_size
        if self.world == 1:
            batches = [order[k:k + size] for k in range(0, len(order), size)]
        else:  # full batches only: every rank must take part in every gradient all-reduce
            if len(order) < size or size < self.world:
                raise ValueError(f"{len(order)} grasps, batch {size}, {self.world} ranks: need a full batch per step")
            batches = [order[k:k + size][self.rank::self.world] for k in range(0, len(order) - size + 1, size)]
        for batch in tqdm(batches, desc=f"epoch {self.epoch}", unit="batch", leave=False, disable=self.rank > 0):
            loss = 0.0
            for hand in {h for h, _ in batch}:  # one graph per hand in a mixed batch
                idx = np.array([i for h, i in batch if h == hand])
                clouds, poses = self._batch(hand, idx)
                cfg = self.config
                physics = (PhysicsTerm(self.hand_models[hand], clouds, poses, cfg.penetration_weight, cfg.contact_weight,
                                       cfg.penetration_margin, links=self.penetration_links.get(hand),
                                       below=cfg.physics_below or None)
                           if cfg.penetration_weight or cfg.contact_weight else None)
                loss = loss + self.model.loss(self.model.object_nodes(clouds), poses, hand, physics=physics,
                                              timesteps=self.timesteps) * len(idx) / len(batch)
            self.optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
            self.optimiser.step()
            if self.average is not None:
                self.average.update(self.denoiser)
            self.step += 1
            losses.append(float(loss.detach()))
        self.scheduler.step()
        self.epoch += 1
        return float(np.mean(losses))

    def _validation_due(self) -> bool:
        every = self.config.validate_every
        return self.validation is not None and every > 0 and (self.epoch % every == 0 or self.epoch == self.config.epochs)

    def validate(self) -> dict[str, float]:
        from planner.grasp_models.inference import GraspGenerator, TROProposer

        wrapped, self.model.denoiser = self.model.denoiser, self.denoiser  # sample without DDP hooks
        self.model.eval()
        try:
            with self._written_weights():
                return self.validation(GraspGenerator(TROProposer(self.model, self.hand_models), self.hand_models, refine=None))  # the model alone
        finally:
            self.model.train()
            self.model.denoiser = wrapped

    def _written_weights(self):
        """The weights validation judges and checkpoints hold: the average when the run keeps one."""
        return self.average.applied(self.denoiser) if self.average is not None else contextlib.nullcontext()

    def checkpoint(self, metrics: dict[str, float] | None = None) -> Path:
        """last.safetensors, the trainer state, and best.safetensors when `metrics` (this epoch's validation)
        beat every earlier epoch's mean success over the hands (the robust verdict's, when validation runs it)."""
        meta = dict(preset=self.config.preset, hands=self.config.hands, dataset=self.config.dataset,
                    dataset_version=DATASET_VERSION, epoch=self.epoch, step=self.step, train=asdict(self.config),
                    weights="average" if self.average is not None else "raw")
        score = None
        if metrics:
            key = "robust" if self.config.validation_robust_trials else "success"
            score = float(np.mean([metrics[f"{h}_{key}"] for h in self.config.hands if f"{h}_{key}" in metrics] or [np.nan]))
        improved = score is not None and np.isfinite(score) and (self.best_validation is None or score > self.best_validation)
        with self._written_weights():
            path = save_checkpoint(self.denoiser, self.out / "last.safetensors", meta, self.model.patch_vqvae)
            if improved:
                self.best_validation = score
                save_checkpoint(self.denoiser, self.best_path, {**meta, "validation": metrics}, self.model.patch_vqvae)
        state = dict(optimiser=self.optimiser.state_dict(), scheduler=self.scheduler.state_dict(),
                     epoch=self.epoch, step=self.step, rng=self.rng.bit_generator.state,
                     weights=self.denoiser.state_dict(), best_validation=self.best_validation)
        if self.average is not None:
            state["average"] = self.average.state_dict()
        tmp = self.state_path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.state_path)
        return path

    def run(self) -> Path:
        log = self.out / "log.csv"
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
        while self.epoch < self.config.epochs:
            start = time.monotonic()
            loss = self.train_epoch()
            if self.rank == 0:
                metrics = self.validate() if self._validation_due() else {}
                append_row(log, {"epoch": self.epoch, "step": self.step, "loss": f"{loss:.6f}",
                                 "lr": self.scheduler.get_last_lr()[0], "seconds": f"{time.monotonic() - start:.1f}",
                                 "validation": json.dumps(metrics) if metrics else ""})
                self.checkpoint(metrics)
            if self.world > 1:
                torch.distributed.barrier()  # ranks wait for rank 0's validation and checkpoint
        return self.out / "last.safetensors"
