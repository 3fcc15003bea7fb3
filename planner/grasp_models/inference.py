"""Grasp generation from a trained T(R,O) checkpoint: object cloud in, grasps
(wrist pose, joints, link poses, IK residual) out, plus a picture of them."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from core.robots.hand_ik import HandIK, HandIKConfig
from planner.grasp_models import DEFAULT_CHECKPOINT
from planner.grasp_models.refine import ABTTA
from planner.grasp_models.config import ABTTAConfig, SamplingConfig
from planner.grasp_models.sampling import TROSampler
from planner.grasp_models.weights import load_checkpoint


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

    def to_grasp_file(self, object_name: str) -> dict:
        """The grasp-file format `deploy eval grasps` reads."""
        return {"grasps": [{"object": object_name, "wrist_pose": w.tolist(),
                            "joints": dict(zip(self.joint_names, map(float, q)))}
                           for w, q in zip(self.wrist_pose, self.joints)]}


class GraspGenerator:
    """T(R,O) sampling -> hand IK -> AB-TTA refinement against the object cloud (`refine=None`: the model's
    grasps as they are, e.g. to measure the model alone)."""

    def __init__(self, model, hands: dict, refine: ABTTAConfig | None = ABTTAConfig(),
                 sampling: SamplingConfig = SamplingConfig()):
        self.model, self.hands = model, hands
        self.sampler = TROSampler(model, sampling)
        # no restarts or Adam polish: they chase < 1 mm fits of FK-consistent targets, which sampled link
        # poses never are; for them they cost 20x the plain least squares and fit no better
        self.ik = {h: HandIK(m, HandIKConfig(restart_above=math.inf)) for h, m in hands.items()}
        self.refiners = {h: ABTTA(m, refine) for h, m in hands.items()} if refine is not None else {}

    @classmethod
    def from_checkpoint(cls, checkpoint: Path = DEFAULT_CHECKPOINT, refine: ABTTAConfig | None = ABTTAConfig(),
                        sampling: SamplingConfig = SamplingConfig()) -> "GraspGenerator":
        if not Path(checkpoint).is_file():
            raise FileNotFoundError(
                f"no grasp model at {checkpoint}; train one with `deploy train grasp --config "
                "configs/models/tro_leap_cpu.yaml` and pass --checkpoint runs/.../last.safetensors")
        model, hands, _ = load_checkpoint(Path(checkpoint))
        return cls(model, hands, refine, sampling)

    def generate(self, cloud: np.ndarray, hand: str, count: int, seed: int = 0,
                 condition: np.ndarray | None = None, support: np.ndarray | None = None) -> GeneratedGrasps:
        """cloud (N, 3) object frame (m); condition (L, 4, 4) link poses of an initial hand status, or
        (count, L, 4, 4) one per grasp; support (4,) the plane the object stands on, in the object frame (normal
        up), which refinement keeps the hand above."""
        if hand not in self.hands:
            raise ValueError(f"this checkpoint knows hands {sorted(self.hands)}, not {hand!r}")
        if not np.isfinite(cloud).all() or len(cloud) < self.model.config.patches:
            raise ValueError(f"object cloud needs >= {self.model.config.patches} finite points, got {len(cloud)}")
        if support is not None and (np.shape(support) != (4,) or not np.isfinite(support).all()
                                    or abs(np.linalg.norm(support[:3]) - 1) > 1e-3):
            raise ValueError(f"support plane must be finite (a, b, c, d) with a unit normal, got {support}")
        start = time.perf_counter()
        clouds = torch.as_tensor(cloud, dtype=torch.float32)[None].expand(count, -1, -1)
        cond = None if condition is None else torch.as_tensor(condition, dtype=torch.float32)
        if cond is not None and cond.dim() == 3:
            cond = cond[None].expand(count, -1, -1, -1)
        if cond is not None and cond.shape[0] != count:
            raise ValueError(f"{cond.shape[0]} conditions for {count} grasps")
        generator = torch.Generator().manual_seed(seed)
        poses = self.sampler(self.model.object_nodes(clouds), hand, generator, cond)
        if not torch.isfinite(poses).all():
            raise RuntimeError("the grasp model produced NaN or inf link poses")
        solved = self.ik[hand].solve(poses)
        model = self.hands[hand]
        wrist, joints = solved.wrist, solved.joints
        if hand in self.refiners:
            wrist, joints = self.refiners[hand].refine(wrist, joints, torch.as_tensor(cloud), support)
        with torch.no_grad():
            links = model.link_poses(joints.to(model.dtype), wrist.to(model.dtype))
            clearance = None
            if support is not None:
                plane = torch.as_tensor(support, dtype=model.dtype)
                clearance = (model.surface_points(links) @ plane[:3] + plane[3]).amin(1).numpy()
        return GeneratedGrasps(
            hand=hand, joint_names=list(model.joint_names), link_names=list(model.link_names),
            wrist_pose=wrist.numpy(), joints=joints.numpy(), link_poses=links.numpy(),
            ik_error=solved.position_error.numpy(), seconds=time.perf_counter() - start,
            support_clearance=clearance,
        )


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
