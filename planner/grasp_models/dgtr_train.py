"""Training DGTR with dynamic-static matching (DSMT, the second seed paper's Algorithm 1) on the project's
grasp dataset.

    DMT  (T0 epochs): Hungarian matching every step, regression + chamfer + self-penetration, no object
                      penetration; the matching's instability logged per epoch (Fig. 5).
    the matches of every training object recorded with the model at the end of DMT.
    SMW  (T1 epochs): the same losses on the recorded (static) matches.
    SMPT (T2 epochs): static matches, object penetration (50) and hand-object distance (10) added.

Each object's targets are a fixed set of its grasps (the most spread wrist positions, farthest-point
sampled once), so a recorded match keeps its meaning; its cloud is a fresh random 512-point subset of its
surface (or of one camera view, `partial_fraction`) every step. Checkpoints are safetensors (weights,
config, hand, stage, epoch as metadata) plus a trainer state, written every epoch: a run resumes. Each
stage's end is kept beside them (`dmt.safetensors` / `smw.safetensors` and their `*_state.pt`), and a run
may begin at another run's stage end (`start_from`): the ablation without static matching, or variants of
the last stage's losses, share one run's earlier stages.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from core.robots.description import load_assembly
from core.robots.hand_model import HandModel, SelfPenetration
from planner.grasp_models.dgtr import (
    DGTR, DGTRConfig, GraspLossWeights, GraspSet, StaticMatches, grasp_loss, match, matching_instability,
)


@dataclass(frozen=True)
class DSMTConfig:
    dataset: str = "data/grasps"
    hand: str = "leap"
    preset: str = "cpu"
    out: str = "runs/dgtr_leap"
    targets: int = 16
    """Target grasps per object (M; the queries N match them one to one when M = N)."""
    objects_per_batch: int = 8
    dynamic_epochs: int = 15
    """T0 (the paper's 15 on DexGraspNet)."""
    warmup_epochs: int = 5
    """T1 (5)."""
    penetration_epochs: int = 5
    """T2 (5)."""
    steps_per_epoch: int = 50
    """Batches per epoch (the dataset's objects are few; an epoch is a fixed number of steps)."""
    static_matching: bool = True
    """False: the ablation of the paper's Table 4 ("w/o Static"): Hungarian matching every
    step in every stage, the penetration stage included, its instability logged throughout."""
    penetration_weight: float = 50.0
    """lambda_6 in SMPT (the paper's 50), on the penetration depths (planner.grasp_models.dgtr.hand_losses)."""
    distance_weight: float = 10.0
    """The hand-object distance loss's weight in SMPT (the paper's 10)."""
    start_from: str = ""
    """A stage end of another run (`.../dmt.safetensors` or `.../smw.safetensors`, its `*_state.pt` beside
    it): a run with no checkpoint of its own in `out` begins there, at that epoch, with its static matches."""
    lr: float = 1e-4
    partial_fraction: float = 0.0
    """Share of clouds from one camera view instead of the whole surface."""
    seed: int = 0

    def stage(self, epoch: int) -> str:
        if epoch < self.dynamic_epochs:
            return "dmt"
        return "smw" if epoch < self.dynamic_epochs + self.warmup_epochs else "smpt"

    @property
    def epochs(self) -> int:
        return self.dynamic_epochs + self.warmup_epochs + self.penetration_epochs

    def stage_end(self, epoch: int) -> str | None:
        """The stage that ends with `epoch` epochs done (dmt, smw), if one does."""
        ends = {self.dynamic_epochs: "dmt", self.dynamic_epochs + self.warmup_epochs: "smw"}
        return ends.get(epoch)


def object_targets(shards, hand: HandModel, count: int) -> dict[str, GraspSet]:
    """Per object id, its fixed target set (1 grasp set of `count`, or all it has): wrist positions spread
    by farthest-point sampling, rotations as unit quaternions (w, x, y, z), joints in the hand model's order."""
    from core.pointcloud import farthest_point_indices

    grouped: dict[str, list] = {}
    for shard in shards:
        grouped.setdefault(shard.object_id, []).append(shard)
    out = {}
    for object_id, parts in sorted(grouped.items()):
        wrist = np.concatenate([p.wrist_pose for p in parts])
        order = [parts[0].joint_names.index(n) for n in hand.joint_names]
        joints = np.concatenate([p.joints[:, order] for p in parts])
        pick = farthest_point_indices(wrist[:, :3, 3], min(count, len(wrist)))
        xyzw = Rotation.from_matrix(wrist[pick, :3, :3]).as_quat()
        out[object_id] = GraspSet(torch.as_tensor(wrist[pick, :3, 3], dtype=torch.float32),
                                  torch.as_tensor(np.roll(xyzw, 1, axis=1), dtype=torch.float32),
                                  torch.as_tensor(joints[pick], dtype=torch.float32))
    return out


def stack(sets: list[GraspSet]) -> GraspSet:
    """One GraspSet of B objects from B of one object each (all with the same number of targets)."""
    return GraspSet(torch.stack([s.translation for s in sets]), torch.stack([s.rotation for s in sets]),
                    torch.stack([s.joints for s in sets]))


class DSMTTrainer:
    def __init__(self, config: DSMTConfig, shards, clouds):
        """`shards`: the training split's ObjectGrasps; `clouds`: a planner.grasp_data.loader.ObjectClouds."""
        self.config, self.clouds = config, clouds
        self.hand = HandModel(load_assembly(config.hand))
        self.spen = SelfPenetration(self.hand)
        kin = self.hand.kinematics
        torch.manual_seed(config.seed)
        self.model = DGTR(DGTRConfig.preset(config.preset), kin.lower.float(), kin.upper.float())
        self.scale = self.model.grasp_scale()
        self.optimiser = torch.optim.AdamW(self.model.parameters(), lr=config.lr)
        targets = object_targets(shards, self.hand, config.targets)
        self.targets = {k: v for k, v in targets.items() if len(v.translation) == config.targets}
        if not self.targets:
            raise ValueError(f"no object has {config.targets} grasps to train on")
        self.ids = sorted(self.targets)
        self.static = StaticMatches()
        self.previous: dict[str, np.ndarray] = {}
        self.epoch = 0
        self.rng = np.random.default_rng(config.seed)
        self.out = Path(config.out)
        self.resumed = self._resume()  # continues a run: its own checkpoint in `out`, or `start_from`

    def _batch(self, ids: list[str]) -> torch.Tensor:
        partial = [self.rng.uniform() < self.config.partial_fraction for _ in ids]
        return torch.as_tensor(np.stack([self.clouds.sample(k, self.rng, p) for k, p in zip(ids, partial)]),
                               dtype=torch.float32)

    def _record_static(self) -> None:
        self.model.eval()
        with torch.no_grad():
            for i in range(0, len(self.ids), self.config.objects_per_batch):
                ids = self.ids[i:i + self.config.objects_per_batch]
                self.static.record(ids, match(self.model(self._batch(ids)), stack([self.targets[k] for k in ids]),
                                              self.scale))

    def run_epoch(self) -> dict[str, float]:
        c = self.config
        stage = c.stage(self.epoch)
        weights = GraspLossWeights(penetration=c.penetration_weight, distance=c.distance_weight) \
            if stage == "smpt" else GraspLossWeights()
        log: dict[str, list[float]] = {}
        moved = []
        self.model.train()
        for _ in range(c.steps_per_epoch):
            ids = [self.ids[k] for k in self.rng.choice(len(self.ids), min(c.objects_per_batch, len(self.ids)), replace=False)]
            clouds, target = self._batch(ids), stack([self.targets[k] for k in ids])
            pred = self.model(clouds)
            if stage == "dmt" or not c.static_matching:
                matches = match(pred, target, self.scale)
                known = [k for k in ids if k in self.previous]
                if known:
                    moved.append(matching_instability([self.previous[k] for k in known],
                                                      [m for k, m in zip(ids, matches) if k in self.previous]))
                self.previous.update(zip(ids, matches))
            else:
                matches = self.static.get(ids)
            loss, terms = grasp_loss(pred, target, matches, self.scale, self.hand, self.spen, clouds, weights)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"epoch {self.epoch}: the DGTR loss is {float(loss)} ({terms})")
            self.optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
            self.optimiser.step()
            for k, v in {"loss": float(loss.detach()), **terms}.items():
                log.setdefault(k, []).append(v)
        self.epoch += 1
        if stage == "dmt" and self.epoch == c.dynamic_epochs and c.static_matching:
            self._record_static()  # Algorithm 1: the matches of the model at the end of DMT, kept from here on
        row = {k: float(np.mean(v)) for k, v in log.items()}
        row.update(epoch=self.epoch, stage=stage, matching_instability=float(np.mean(moved)) if moved else 0.0)
        return row

    def checkpoint(self) -> Path:
        """The model and the trainer state after the epochs done, and a copy of both when a stage ends."""
        import shutil

        from planner.grasp_models.weights import save_checkpoint

        meta = {"model": "dgtr", "preset": self.config.preset, "hand": self.config.hand, "epoch": self.epoch,
                "train": asdict(self.config), "dgtr": asdict(self.model.config)}
        path = save_checkpoint(self.model, self.out / "last.safetensors", meta)
        state = self.out / "trainer_state.pt"
        tmp = state.with_suffix(".tmp")  # written whole, then renamed: a run stopped mid-write still resumes
        torch.save(dict(optimiser=self.optimiser.state_dict(), epoch=self.epoch, rng=self.rng.bit_generator.state,
                        static=self.static.as_dict(), previous={k: m.tolist() for k, m in self.previous.items()}),
                   tmp)
        tmp.replace(state)
        stage = self.config.stage_end(self.epoch)
        if stage:
            shutil.copyfile(path, self.out / f"{stage}.safetensors")
            shutil.copyfile(state, self.out / f"{stage}_state.pt")
        return path

    def _resume(self) -> bool:
        """Continue from the checkpoint in `out`, if there is one, else begin at `start_from` if given; False
        when the run starts afresh."""
        if (self.out / "trainer_state.pt").is_file():
            self._load(self.out / "last.safetensors", self.out / "trainer_state.pt")
            return True
        if not self.config.start_from:
            return False
        weights = Path(self.config.start_from)
        state = weights.with_name(weights.stem + "_state.pt")
        if not weights.is_file() or not state.is_file():
            raise FileNotFoundError(f"start_from {weights}: needs the file and {state.name} beside it (a stage end "
                                    f"that a DSMT run writes when its stage is done)")
        self._load(weights, state)
        return True

    def _load(self, weights: Path, state_path: Path) -> None:
        from safetensors.torch import load_file

        from planner.grasp_models.weights import checkpoint_metadata

        saved = DGTRConfig.from_metadata(self.config.preset, checkpoint_metadata(weights).get("dgtr"))
        if saved != self.model.config:
            raise ValueError(f"{weights} was trained with another DGTR config ({saved}) than this run's "
                             f"({self.model.config}): give the run another `out`")
        self.model.load_state_dict(load_file(str(weights)))
        state = torch.load(state_path, weights_only=True)  # tensors and plain data only: a shared state file runs no code
        self.optimiser.load_state_dict(state["optimiser"])
        self.epoch, self.rng.bit_generator.state = state["epoch"], state["rng"]
        self.static = StaticMatches.from_dict(state["static"])
        self.previous = {k: np.asarray(m) for k, m in state["previous"].items()}

    def run(self) -> Path:
        """DSMT's epochs from where the trainer resumed; a log.csv row and a checkpoint per epoch."""
        from tqdm import tqdm

        from planner.grasp_models.training_log import append_row

        log = self.out / "log.csv"
        self.out.mkdir(parents=True, exist_ok=True)
        for _ in tqdm(range(self.epoch, self.config.epochs), desc="DSMT epochs", initial=self.epoch,
                      total=self.config.epochs):
            append_row(log, self.run_epoch())
            self.checkpoint()
        return self.out / "last.safetensors"
