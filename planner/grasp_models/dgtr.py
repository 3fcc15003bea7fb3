"""DGTR, the Dexterous Grasp TRansformer (second seed paper, Sec. 3.1-3.3 and 3.5): a set of N diverse grasps
from an object cloud in one forward pass.

    cloud (B, M, 3) -> PointNet++ encoder (three set-abstraction layers) -> M' points with features
      -> transformer decoder over N learnable grasp queries (the raw points through an MLP as the
         features' position embedding) -> three heads per query: wrist translation and joint angles through
         a sigmoid onto their ranges, wrist rotation as a unit quaternion.

Training matches the N predictions to an object's target grasps with the Hungarian algorithm on Eq. 5's
cost (`match`); DSMT (Algorithm 1) records the matches at the end of the dynamic stage and keeps them
(`StaticMatches`), and `matching_instability` measures how much the matches move between epochs (Fig. 5).
Hand-agnostic: the joint count and limits come from the hand's robot description.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch
from torch import nn

from core.pointcloud import farthest_points, gather_points


@dataclass(frozen=True)
class SetAbstraction:
    centres: int
    """Points kept (farthest-point sampling)."""
    neighbours: int
    """Points grouped around each centre (nearest neighbours; PointNet++ uses a ball of fixed radius, a
    fixed count keeps the shapes static)."""
    widths: tuple[int, ...]
    """The shared MLP's layer widths; the last is the layer's feature width."""


@dataclass(frozen=True)
class DGTRConfig:
    queries: int = 16
    """N: grasps predicted per object in one pass (the paper's 16)."""
    encoder: tuple[SetAbstraction, ...] = (
        SetAbstraction(256, 32, (64, 64, 128)),
        SetAbstraction(64, 32, (128, 128, 256)),
        SetAbstraction(32, 16, (256, 256, 256)),
    )
    width: int = 256
    heads: int = 8
    decoder_layers: int = 4
    translation_range: float = 0.25
    """m: the wrist's position in the object frame is predicted inside this cube (each axis +-)."""
    point_scale: float = 0.05
    """m: the cloud enters the encoder (and the position embedding) in units of this length. In metres a
    neighbourhood's offsets are ~1 cm, so under default initialisation every feature sat at its bias and the
    model gave every object the same grasps."""
    encoder_norm: bool = True
    """Batch norm in the set abstractions' shared MLPs (as PointNet++ has): without it the points' variation
    shrinks layer by layer."""

    @classmethod
    def preset(cls, name: str) -> "DGTRConfig":
        if name == "tiny":  # unit tests
            return cls(encoder=(SetAbstraction(32, 8, (32, 32)), SetAbstraction(16, 8, (32, 64))), width=64,
                       heads=4, decoder_layers=2)
        if name == "cpu":  # trains on the project's dataset on a 2-core CPU
            return cls(width=128, heads=4, decoder_layers=3)
        if name == "paper":
            return cls()
        raise ValueError(f"unknown DGTR preset {name!r} (tiny, cpu, paper)")

    @classmethod
    def from_metadata(cls, preset: str, saved: dict | None) -> "DGTRConfig":
        """The config a checkpoint was trained with: its preset, with the fields its metadata records. A
        field missing from older metadata takes the value those checkpoints were trained with (`LEGACY_FIELDS`)."""
        saved = saved or {}
        known = {f.name for f in fields(cls)} - {"encoder"}
        changes = {k: v for k, v in {**LEGACY_FIELDS, **saved}.items() if k in known}
        return replace(cls.preset(preset), **changes)


LEGACY_FIELDS = {"point_scale": 1.0, "encoder_norm": False}
"""DGTRConfig fields added after checkpoints were shipped, at the values those checkpoints used (metres, no
norm), so an old file loads as it was trained."""


@dataclass(frozen=True)
class GraspSet:
    """N grasps per object, in the object frame."""

    translation: torch.Tensor
    """(B, N, 3) wrist position, m."""
    rotation: torch.Tensor
    """(B, N, 4) wrist orientation, unit quaternions (w, x, y, z)."""
    joints: torch.Tensor
    """(B, N, dof) joint angles, rad, inside the hand's limits."""

    def wrist_poses(self) -> torch.Tensor:
        """(B, N, 4, 4) wrist poses."""
        w, x, y, z = self.rotation.unbind(-1)
        rot = torch.stack([
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ], -1).reshape(*self.rotation.shape[:-1], 3, 3)
        pose = torch.zeros(*self.rotation.shape[:-1], 4, 4, dtype=rot.dtype, device=rot.device)
        pose[..., :3, :3], pose[..., :3, 3], pose[..., 3, 3] = rot, self.translation, 1.0
        return pose


class PointwiseBatchNorm(nn.BatchNorm1d):
    """Batch norm over the last (feature) dimension of a tensor of any leading shape."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.reshape(-1, x.shape[-1])).reshape(x.shape)


def _mlp(widths: tuple[int, ...], final_activation: bool = True, norm: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if final_activation or k < len(widths) - 2:
            if norm:
                layers.append(PointwiseBatchNorm(b))
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SetAbstractionLayer(nn.Module):
    """PointNet++'s set abstraction: farthest-point centres, their nearest neighbours in the layer's input
    (positions relative to the centre, with the input features), a shared MLP, a max over the group."""

    def __init__(self, spec: SetAbstraction, in_features: int, norm: bool):
        super().__init__()
        self.spec = spec
        self.mlp = _mlp((3 + in_features, *spec.widths), norm=norm)

    def forward(self, points: torch.Tensor, features: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        centres = gather_points(points, farthest_points(points, self.spec.centres))
        k = min(self.spec.neighbours, points.shape[1])
        near = torch.cdist(centres, points).topk(k, dim=-1, largest=False).indices  # (B, C, k)
        batch = torch.arange(points.shape[0], device=points.device)[:, None, None]
        grouped = points[batch, near] - centres[:, :, None]
        if features is not None:
            grouped = torch.cat([grouped, features[batch, near]], -1)
        return centres, self.mlp(grouped).amax(2)


class DGTR(nn.Module):
    def __init__(self, config: DGTRConfig, lower: torch.Tensor, upper: torch.Tensor):
        """`lower`, `upper` (dof,): the hand's joint limits (its robot description), which the joint head's
        sigmoid spans."""
        super().__init__()
        self.config = config
        self.register_buffer("lower", torch.as_tensor(lower, dtype=torch.float32))
        self.register_buffer("upper", torch.as_tensor(upper, dtype=torch.float32))
        layers, width = [], 0
        for spec in config.encoder:
            layers.append(SetAbstractionLayer(spec, width, config.encoder_norm))
            width = spec.widths[-1]
        self.encoder = nn.ModuleList(layers)
        d = config.width
        self.features = nn.Linear(width, d)
        self.position = _mlp((3, d, d), final_activation=False)
        self.queries = nn.Embedding(config.queries, d)
        layer = nn.TransformerDecoderLayer(d, config.heads, 4 * d, dropout=0.0, batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, config.decoder_layers)
        self.translation_head = _mlp((d, d, 3), final_activation=False)
        self.rotation_head = _mlp((d, d, 4), final_activation=False)
        self.joint_head = _mlp((d, d, len(self.lower)), final_activation=False)

    def grasp_scale(self) -> "GraspScale":
        """The heads' ranges, the units the regression and the matching measure errors in."""
        return GraspScale(2.0 * self.config.translation_range, self.upper - self.lower)

    def encode(self, clouds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """clouds (B, M, 3), object frame (m) -> the encoder's M' centres (in units of `point_scale`) and
        their features."""
        points, features = clouds / self.config.point_scale, None
        for layer in self.encoder:
            points, features = layer(points, features)
        return points, features

    def forward(self, clouds: torch.Tensor) -> GraspSet:
        """clouds (B, M, 3), object frame (m) -> N grasps per cloud."""
        points, features = self.encode(clouds)
        memory = self.features(features) + self.position(points)
        grasp = self.decoder(self.queries.weight.expand(len(clouds), -1, -1), memory)
        r = self.config.translation_range
        rotation = self.rotation_head(grasp)
        return GraspSet(
            translation=(2.0 * torch.sigmoid(self.translation_head(grasp)) - 1.0) * r,
            rotation=rotation / rotation.norm(dim=-1, keepdim=True).clamp(min=1e-8),
            joints=self.lower + torch.sigmoid(self.joint_head(grasp)) * (self.upper - self.lower),
        )


@dataclass(frozen=True)
class GraspScale:
    """Translations and joints are compared in units of their heads' ranges, with a smooth L1 that turns
    linear beyond `beta` of a range: in metres and radians a wrist 5 cm off cost less than a 20 deg turn and
    both sat in smooth L1's flat quadratic part."""

    translation: float
    """m: the translation head's span (2 x DGTRConfig.translation_range)."""
    joints: torch.Tensor
    """(dof,) rad: the joint head's span per joint (upper - lower)."""
    beta: float = 0.01

    def error(self, pred_t: torch.Tensor, target_t: torch.Tensor, pred_q: torch.Tensor, target_q: torch.Tensor
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per pair, the translation's and the joints' smooth L1 error, averaged over their dimensions."""
        t = nn.functional.smooth_l1_loss(pred_t / self.translation, target_t / self.translation,
                                         reduction="none", beta=self.beta).mean(-1)
        q = nn.functional.smooth_l1_loss(pred_q / self.joints, target_q / self.joints,
                                         reduction="none", beta=self.beta).mean(-1)
        return t, q


@dataclass(frozen=True)
class MatchingWeights:
    """Eq. 5's cost weights omega (the paper's 2 / 1 / 2)."""

    translation: float = 2.0
    joints: float = 1.0
    rotation: float = 2.0


def pair_costs(pred: GraspSet, target: GraspSet, b: int, scale: GraspScale,
               weights: MatchingWeights = MatchingWeights()) -> torch.Tensor:
    """(N, M) cost of each prediction against each target grasp of object b: smooth-L1 translation and
    joints in units of their ranges (per dimension, averaged), 1 - |<q, q_hat>| rotation."""
    n, m = len(pred.translation[b]), len(target.translation[b])
    t, q = scale.error(pred.translation[b][:, None].expand(-1, m, -1), target.translation[b][None].expand(n, -1, -1),
                       pred.joints[b][:, None].expand(-1, m, -1), target.joints[b][None].expand(n, -1, -1))
    r = 1.0 - (pred.rotation[b] @ target.rotation[b].T).abs()
    return weights.translation * t + weights.joints * q + weights.rotation * r


def match(pred: GraspSet, target: GraspSet, scale: GraspScale, weights: MatchingWeights = MatchingWeights()
          ) -> list[np.ndarray]:
    """Per object, the Hungarian assignment (Eq. 6): target index per prediction, -1 for a prediction left
    unmatched when there are fewer targets than queries."""
    from scipy.optimize import linear_sum_assignment

    out = []
    with torch.no_grad():
        for b in range(len(pred.translation)):
            rows, cols = linear_sum_assignment(pair_costs(pred, target, b, scale, weights).cpu().numpy())
            assigned = np.full(len(pred.translation[b]), -1)
            assigned[rows] = cols
            out.append(assigned)
    return out


def matching_instability(before: list[np.ndarray], after: list[np.ndarray]) -> float:
    """Share of matched queries whose target changed between two matchings of the same objects (DN-DETR's IS
    measure, the paper's Fig. 5): 0 stable, 1 every query re-assigned."""
    changed = total = 0
    for a, b in zip(before, after):
        both = (a >= 0) & (b >= 0)
        changed += int((a[both] != b[both]).sum())
        total += int(both.sum())
    return changed / total if total else 0.0


class StaticMatches:
    """DSMT's static matching: the assignment of each training object recorded once (at the end of the
    dynamic stage) and reused for the rest of training, keyed by the object's id."""

    def __init__(self):
        self._by_object: dict[str, np.ndarray] = {}

    def record(self, object_ids: list[str], matches: list[np.ndarray]) -> None:
        for key, m in zip(object_ids, matches):
            self._by_object[key] = np.asarray(m).copy()

    def get(self, object_ids: list[str]) -> list[np.ndarray]:
        missing = [k for k in object_ids if k not in self._by_object]
        if missing:
            raise KeyError(f"no recorded match for objects {missing[:5]}: record them at the end of the dynamic stage")
        return [self._by_object[k] for k in object_ids]

    def __len__(self) -> int:
        return len(self._by_object)

    def as_dict(self) -> dict[str, list[int]]:
        return {k: m.tolist() for k, m in self._by_object.items()}

    @classmethod
    def from_dict(cls, data: dict[str, list[int]]) -> "StaticMatches":
        out = cls()
        out.record(list(data), [np.asarray(m) for m in data.values()])
        return out


@dataclass(frozen=True)
class RegressionWeights:
    """Eq. 4's lambda_1..3 (the paper's 10 / 10 / 10)."""

    translation: float = 10.0
    joints: float = 10.0
    rotation: float = 10.0


def regression_loss(pred: GraspSet, target: GraspSet, matches: list[np.ndarray], scale: GraspScale,
                    weights: RegressionWeights = RegressionWeights()) -> torch.Tensor:
    """Eq. 4 averaged over the matched pairs of every object."""
    terms = []
    for b, assigned in enumerate(matches):
        rows = np.flatnonzero(assigned >= 0)
        if not len(rows):
            continue
        cols = torch.as_tensor(assigned[rows], device=pred.translation.device)
        rows = torch.as_tensor(rows, device=pred.translation.device)
        t, q = scale.error(pred.translation[b][rows], target.translation[b][cols], pred.joints[b][rows],
                           target.joints[b][cols])
        r = 1.0 - (pred.rotation[b][rows] * target.rotation[b][cols]).sum(-1).abs()
        terms.append(weights.translation * t + weights.joints * q + weights.rotation * r)
    if not terms:
        raise ValueError("no matched pair in the batch")
    return torch.cat(terms).mean()


@dataclass(frozen=True)
class GraspLossWeights:
    """Eq. 7 beside Eq. 4: lambda_4 chamfer, lambda_5 self-penetration, lambda_6 object penetration (0 until
    DSMT's last stage, then 50), and the hand-object distance loss (0, then 10)."""

    chamfer: float = 1.0
    self_penetration: float = 10.0
    penetration: float = 0.0
    distance: float = 0.0


def hand_losses(hand, self_penetration, pred: GraspSet, target: GraspSet, matches: list[np.ndarray],
                clouds: torch.Tensor, contact_threshold: float = 0.02, chamfer_stride: int = 8) -> dict[str, torch.Tensor]:
    """The hand-shape terms over every matched prediction, each averaged over the hands: `chamfer` between the
    predicted and the target hand's surface samples (m^2), `self_penetration`
    (core.robots.hand_model.SelfPenetration), `penetration` (the depths of the object points inside the
    predicted hand, m, summed per hand) and `distance` (Eq. 1: the distances of the hand's contact candidates
    within `contact_threshold` (tau, m) of the object, summed per hand).
    Depths, not the paper's squared depths: squared, the push fades to nothing at the surface (a point 1 mm
    deep pushes a tenth as hard as one 1 cm deep) while Eq. 1's pull does not; linear, each point inside
    pushes with the same 50 per metre and the two meet at the surface. Summed as Eq. 1 has it, not averaged
    over the candidates: averaged, the push won and left hands 8 mm off the object (on the validation objects,
    13 % success with AB-TTA against 70 % summed; docs/benchmarks.md).
    `hand`: the HandModel whose joint order the grasps use; the chamfer term uses every `chamfer_stride`-th
    surface sample (all 2,176 of the LEAP hand's, for 128 hands a batch, took 10 GB)."""
    rows, cols, objects = [], [], []
    for b, assigned in enumerate(matches):
        keep = np.flatnonzero(assigned >= 0)
        rows += [b * pred.joints.shape[1] + i for i in keep]
        cols += [b * target.joints.shape[1] + j for j in assigned[keep]]
        objects += [b] * len(keep)
    if not rows:
        raise ValueError("no matched pair in the batch")
    dtype = hand.dtype

    def poses(grasps: GraspSet, index: list[int]) -> torch.Tensor:
        wrist = grasps.wrist_poses().flatten(0, 1)[index].to(dtype)
        return hand.link_poses(grasps.joints.flatten(0, 1)[index].to(dtype), wrist)

    predicted = poses(pred, rows)
    with torch.no_grad():
        wanted = poses(target, cols)
    a, b = hand.surface_points(predicted)[:, ::chamfer_stride], hand.surface_points(wanted)[:, ::chamfer_stride]
    d = torch.cdist(a, b).square()
    cloud = clouds[torch.as_tensor(objects)].to(dtype)
    inside = hand.signed_distance(cloud, predicted).clamp(max=0.0)
    tips = hand.contact_candidates(predicted)
    near = torch.cdist(tips, cloud).amin(-1)
    return {
        "chamfer": (d.amin(2).mean(1) + d.amin(1).mean(1)).mean(),
        "self_penetration": self_penetration(predicted).mean(),
        "penetration": (-inside).sum(1).mean(),
        "distance": (near * (near < contact_threshold)).sum(1).mean(),
    }


def grasp_loss(pred: GraspSet, target: GraspSet, matches: list[np.ndarray], scale: GraspScale, hand,
               self_penetration, clouds: torch.Tensor, weights: GraspLossWeights = GraspLossWeights(),
               regression: RegressionWeights = RegressionWeights()) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 7 (with the distance term of DSMT's last stage): the total and each term, for logging."""
    terms = hand_losses(hand, self_penetration, pred, target, matches, clouds)
    terms["regression"] = regression_loss(pred, target, matches, scale, regression)
    total = (terms["regression"] + weights.chamfer * terms["chamfer"] + weights.self_penetration * terms["self_penetration"]
             + weights.penetration * terms["penetration"] + weights.distance * terms["distance"])
    return total, {k: float(v.detach()) for k, v in terms.items()}
