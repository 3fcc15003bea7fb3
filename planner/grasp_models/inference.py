"""Grasp generation from a trained checkpoint, T(R,O) or DGTR: object cloud in, grasps (wrist pose, joints,
link poses, IK residual) out, plus a picture of them."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from core.robots.hand_ik import HandIK, HandIKConfig
from planner.grasp_models import DEFAULT_CHECKPOINT
from planner.grasp_models.refine import ABTTA
from planner.grasp_models.config import ABTTAConfig, SamplingConfig
from planner.grasp_models.sampling import TROSampler
from planner.grasp_models.weights import checkpoint_model, load_checkpoint, load_dgtr_checkpoint


@dataclass(frozen=True)
class GeneratedGrasps:
    hand: str
    joint_names: list[str]
    link_names: list[str]
    wrist_pose: np.ndarray  # (K, 4, 4) object frame
    joints: np.ndarray  # (K, n)
    link_poses: np.ndarray  # (K, L, 4, 4) of the returned hand (FK of wrist + joints)
    ik_error: np.ndarray  # (K,) worst link-origin residual of the IK to the model's link poses, m
    seconds: float
    support_clearance: np.ndarray | None = None
    """(K,) height of the hand's lowest surface point over the support plane (m; negative: into the table),
    when a support plane was given."""

    def take(self, index: np.ndarray) -> "GeneratedGrasps":
        """These grasps at `index` (e.g. a ranking's best few)."""
        clearance = None if self.support_clearance is None else self.support_clearance[index]
        return replace(self, wrist_pose=self.wrist_pose[index], joints=self.joints[index],
                       link_poses=self.link_poses[index], ik_error=self.ik_error[index], support_clearance=clearance)

    def to_grasp_file(self, object_name: str) -> dict:
        """The grasp-file format `deploy eval grasps` reads."""
        return {"grasps": [{"object": object_name, "wrist_pose": w.tolist(),
                            "joints": dict(zip(self.joint_names, map(float, q)))}
                           for w, q in zip(self.wrist_pose, self.joints)]}


@dataclass(frozen=True)
class Proposals:
    """A model's grasps before refinement, object frame."""

    wrist: torch.Tensor  # (K, 4, 4)
    joints: torch.Tensor  # (K, n), the hand model's joint order
    ik_error: torch.Tensor  # (K,) m; 0 for a model that predicts joints itself

    def take(self, index: torch.Tensor) -> "Proposals":
        return Proposals(self.wrist[index], self.joints[index], self.ik_error[index])


def palm_angles(palms: torch.Tensor, preferred: torch.Tensor) -> torch.Tensor:
    """(K,) the rotation angle (rad) from each of `palms` (K, 3, 3) to the nearest of `preferred` (P, 3, 3)."""
    cosine = ((torch.einsum("kij,pij->kp", palms, preferred) - 1) / 2).clamp(-1, 1)
    return torch.arccos(cosine).amin(1)


class TROProposer:
    """T(R,O): DDIM sampling of the hand's link poses (unconditioned, or from an initial hand status), then
    hand IK to a wrist pose and joints."""

    conditioned = True

    def __init__(self, model, hands: dict, sampling: SamplingConfig = SamplingConfig()):
        self.model, self.sampler = model, TROSampler(model, sampling)
        # no restarts or Adam polish: they chase < 1 mm fits of FK-consistent targets, which sampled link
        # poses never are; for them they cost 20x the plain least squares and fit no better
        self.ik = {h: HandIK(m, HandIKConfig(restart_above=math.inf)) for h, m in hands.items()}

    @property
    def points(self) -> int:
        return self.model.config.points

    @property
    def min_points(self) -> int:
        return self.model.config.patches

    def __call__(self, cloud: torch.Tensor, hand: str, count: int, generator: torch.Generator,
                 condition: torch.Tensor | None) -> Proposals:
        if condition is not None and condition.dim() == 3:
            condition = condition[None].expand(count, -1, -1, -1)
        if condition is not None and condition.shape[0] != count:
            raise ValueError(f"{condition.shape[0]} conditions for {count} grasps")
        poses = self.sampler(self.model.object_nodes(cloud[None].expand(count, -1, -1)), hand, generator, condition)
        if not torch.isfinite(poses).all():
            raise RuntimeError("the grasp model produced NaN or inf link poses")
        solved = self.ik[hand].solve(poses)
        return Proposals(solved.wrist, solved.joints, solved.position_error)


DGTR_POINTS = 512
"""Points of the clouds DGTR is trained on (planner.grasp_data.loader.ObjectClouds)."""


class DGTRProposer:
    """DGTR: N grasps (wrist pose and joints) in one forward pass; more than N take further passes, each over
    another random `points`-point subset (or order) of the cloud, which moves the encoder's farthest-point
    centres."""

    conditioned = False

    def __init__(self, model):
        self.model = model

    @property
    def points(self) -> int:
        return DGTR_POINTS

    @property
    def min_points(self) -> int:
        return self.model.config.encoder[0].centres

    @torch.no_grad()
    def __call__(self, cloud: torch.Tensor, hand: str, count: int, generator: torch.Generator,
                 condition: torch.Tensor | None) -> Proposals:
        if condition is not None:
            raise ValueError("DGTR is not conditioned on a hand status: sample it unconditioned")
        passes = -(-count // self.model.config.queries)
        clouds = torch.stack([cloud[torch.randperm(len(cloud), generator=generator)[:self.points]]
                              for _ in range(passes)])
        grasps = self.model(clouds.float())
        wrist = grasps.wrist_poses().flatten(0, 1)[:count].double()
        joints = grasps.joints.flatten(0, 1)[:count].double()
        if not (torch.isfinite(wrist).all() and torch.isfinite(joints).all()):
            raise RuntimeError("the grasp model produced NaN or inf grasps")
        return Proposals(wrist, joints, torch.zeros(count, dtype=torch.float64))


class GraspGenerator:
    """A grasp model's proposals (T(R,O) or DGTR) -> AB-TTA refinement against the object cloud
    (`refine=None`: the model's grasps as they are, e.g. to measure the model alone)."""

    def __init__(self, proposer: TROProposer | DGTRProposer, hands: dict, refine: ABTTAConfig | None = ABTTAConfig()):
        self.proposer, self.hands = proposer, hands
        self.refiners = {h: ABTTA(m, refine) for h, m in hands.items()} if refine is not None else {}

    @classmethod
    def from_checkpoint(cls, checkpoint: Path = DEFAULT_CHECKPOINT, refine: ABTTAConfig | None = ABTTAConfig(),
                        sampling: SamplingConfig = SamplingConfig(), model: str | None = None) -> "GraspGenerator":
        """Either model's checkpoint (its metadata says which; `model`, when given, must agree); `sampling`
        applies to T(R,O)."""
        if not Path(checkpoint).is_file():
            recipe = "dgtr --config configs/models/dgtr_leap_cpu.yaml" if model == "dgtr" else \
                "grasp --config configs/models/tro_leap_cpu.yaml"
            raise FileNotFoundError(f"no grasp model at {checkpoint}; train one with `deploy train {recipe}` "
                                    "and pass --checkpoint runs/.../last.safetensors")
        held = checkpoint_model(Path(checkpoint))
        if model is not None and model != held:
            raise ValueError(f"{checkpoint} holds a {held} model, not {model}")
        if held == "dgtr":
            model, hands, _ = load_dgtr_checkpoint(Path(checkpoint))
            return cls(DGTRProposer(model), hands, refine)
        model, hands, _ = load_checkpoint(Path(checkpoint))
        return cls(TROProposer(model, hands, sampling), hands, refine)

    @property
    def points(self) -> int:
        """Object points the model is trained on."""
        return self.proposer.points

    @property
    def conditioned(self) -> bool:
        """Whether `generate` takes an initial hand status."""
        return self.proposer.conditioned

    def generate(self, cloud: np.ndarray, hand: str, count: int, seed: int = 0,
                 condition: np.ndarray | None = None, support: np.ndarray | None = None,
                 palms: np.ndarray | None = None, oversample: int = 1,
                 refine_cloud: np.ndarray | None = None) -> GeneratedGrasps:
        """cloud (N, 3) object frame (m); condition (L, 4, 4) link poses of an initial hand status, or
        (count, L, 4, 4) one per grasp (conditioned models only); support (4,) the plane the object stands on,
        in the object frame (normal up), which refinement keeps the hand above; palms (P, 4, 4) palm poses
        (object frame) to select by, for a model that takes no condition: `oversample` x `count` grasps are
        proposed and the `count` whose palm orientation is nearest one of them are refined and returned;
        refine_cloud (M, 3) the points AB-TTA keeps the hand out of and in contact with, when they differ from
        what the model sees (one camera's view completed behind, e.g. perception.shape_completion)."""
        if hand not in self.hands:
            raise ValueError(f"this checkpoint knows hands {sorted(self.hands)}, not {hand!r}")
        if not np.isfinite(cloud).all() or len(cloud) < self.proposer.min_points:
            raise ValueError(f"object cloud needs >= {self.proposer.min_points} finite points, got {len(cloud)}")
        if support is not None and (np.shape(support) != (4,) or not np.isfinite(support).all()
                                    or abs(np.linalg.norm(support[:3]) - 1) > 1e-3):
            raise ValueError(f"support plane must be finite (a, b, c, d) with a unit normal, got {support}")
        start = time.perf_counter()
        cond = None if condition is None else torch.as_tensor(condition, dtype=torch.float32)
        if oversample < 1 or (oversample > 1 and palms is None):
            raise ValueError(f"oversample {oversample}: needs palms to select by and must be >= 1")
        model = self.hands[hand]
        proposed = self.proposer(torch.as_tensor(cloud, dtype=torch.float32), hand, count * oversample,
                                 torch.Generator().manual_seed(seed), cond)
        if palms is not None:
            with torch.no_grad():
                links = model.link_poses(proposed.joints.to(model.dtype), proposed.wrist.to(model.dtype))
                palm = links[:, model.link_names.index(model.kinematics.assembly.palm_link), :3, :3]
                angle = palm_angles(palm, torch.as_tensor(np.asarray(palms)[:, :3, :3], dtype=model.dtype))
            proposed = proposed.take(torch.argsort(angle, stable=True)[:count])
        wrist, joints = proposed.wrist, proposed.joints
        if hand in self.refiners:
            target = cloud if refine_cloud is None else np.asarray(refine_cloud)
            if not np.isfinite(target).all() or target.ndim != 2 or target.shape[1] != 3:
                raise ValueError(f"refine_cloud must be finite (M, 3) points, got {target.shape}")
            wrist, joints = self.refiners[hand].refine(wrist, joints, torch.as_tensor(target), support)
        with torch.no_grad():
            links = model.link_poses(joints.to(model.dtype), wrist.to(model.dtype))
            clearance = None
            if support is not None:
                plane = torch.as_tensor(support, dtype=model.dtype)
                clearance = (model.surface_points(links) @ plane[:3] + plane[3]).amin(1).numpy()
        return GeneratedGrasps(
            hand=hand, joint_names=list(model.joint_names), link_names=list(model.link_names),
            wrist_pose=wrist.numpy(), joints=joints.numpy(), link_poses=links.numpy(),
            ik_error=proposed.ik_error.numpy(), seconds=time.perf_counter() - start,
            support_clearance=clearance,
        )


def contact_ranking(grasps: GeneratedGrasps, cloud: np.ndarray, hand_model, contact_threshold: float = 0.01,
                    max_penetration: float = 0.005) -> np.ndarray:
    """Grasp indices best first by what the object cloud alone tells (DGTR's DGTR*: "the number of contact
    points and object penetration"): grasps whose deepest cloud point inside the hand is within
    `max_penetration` (m) before those deeper, then by the palmar contact candidates within
    `contact_threshold` (m) of the cloud, most first, then by the depth, shallowest first."""
    with torch.no_grad():
        links = torch.as_tensor(grasps.link_poses, dtype=hand_model.dtype)
        points = torch.as_tensor(cloud, dtype=hand_model.dtype)
        contacts = (torch.cdist(hand_model.contact_candidates(links), points[None].expand(len(links), -1, -1))
                    .amin(-1) < contact_threshold).sum(-1).numpy()
        depth = (-hand_model.signed_distance(points[None].expand(len(links), -1, -1), links)).amax(-1).clamp(min=0).numpy()
    return np.lexsort((depth, -contacts, depth > max_penetration))


def plot_grasps(path: Path, cloud: np.ndarray, grasps: GeneratedGrasps, hand_model, columns: int = 4) -> Path:
    """A grid of 3D views, one per grasp: object points and the hand's surface."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(grasps.joints)
    rows = int(np.ceil(k / columns))
    fig = plt.figure(figsize=(3 * columns, 3 * rows))
    q = torch.as_tensor(grasps.joints, dtype=hand_model.dtype)
    wrist = torch.as_tensor(grasps.wrist_pose, dtype=hand_model.dtype)
    hand_points = hand_model.surface_points(hand_model.link_poses(q, wrist)).numpy()
    for i in range(k):
        ax = fig.add_subplot(rows, columns, i + 1, projection="3d")
        ax.scatter(*cloud[::2].T, s=1, c="tab:gray")
        ax.scatter(*hand_points[i, ::3].T, s=1, c="tab:orange")
        ax.set_title(f"#{i} IK {grasps.ik_error[i] * 1e3:.1f} mm", fontsize=8)
        ax.set_axis_off()
        centre = cloud.mean(0)
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            setter(c - 0.15, c + 0.15)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
