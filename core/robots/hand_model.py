"""A floating hand for grasp models, grasp synthesis and metrics, batched in torch:
link poses, per-link point clouds and BPS features, surface and contact-candidate
points, and a differentiable signed distance to the hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from core.pointcloud import basis_points, bps_encode, farthest_point_indices, normalize_to_unit_ball
from core.robots.description import Assembly
from core.robots.geometry import Primitive, box_sdf, collision_primitives, cylinder_sdf, sample_link_surface, sphere_sdf
from core.robots.kinematics import Kinematics


def flexing_joints(lower, upper, home):
    """Joints that open mostly one way from home, towards their upper limit (finger flexion); the others
    (side-to-side) move symmetrically about it. Arrays or tensors, elementwise."""
    return (upper - home) > 1.5 * (home - lower)


@dataclass(frozen=True)
class HandModelConfig:
    points_per_link: int = 128
    bps_basis_points: int = 124  # T(R,O) Sec. III-A
    seed: int = 0


def _transform(poses: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """poses (B, L, 4, 4), points (L, n, 3) in link frames -> (B, L, n, 3)."""
    return torch.einsum("blij,lnj->blni", poses[..., :3, :3], points) + poses[:, :, None, :3, 3]


class HandModel:
    """Everything is indexed by `link_names`: the hand links that have collision geometry."""

    def __init__(
        self,
        assembly: Assembly,
        config: HandModelConfig = HandModelConfig(),
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ):
        if assembly.arm is not None:
            raise ValueError("HandModel takes a hand alone (load_assembly(hand)), not an arm assembly")
        hand_cfg = assembly.hand.config
        prims = collision_primitives(assembly)
        self.link_names = list(prims)
        self.fingertip_names = list(hand_cfg.fingertip_links)
        self.kinematics = Kinematics(assembly, links=self.link_names + self.fingertip_names, dtype=dtype, device=device)
        self.joint_names = self.kinematics.joint_names
        self.dtype, self.device = dtype, torch.device(device)
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731

        rng = np.random.default_rng(config.seed)
        clouds, normals = zip(*(sample_link_surface(prims[n], config.points_per_link, rng) for n in self.link_names))
        self.link_points = as_t(np.stack(clouds))  # (L, n, 3) link frames
        self.link_normals = as_t(np.stack(normals))

        self.contact_points, self.contact_links = self._contact_candidates(prims, hand_cfg.contact, rng)
        self.contact_points, self.contact_links = as_t(self.contact_points), torch.as_tensor(self.contact_links, device=device)

        self.bps_basis = as_t(basis_points(config.bps_basis_points, config.seed))
        unit, centre, scale = normalize_to_unit_ball(self.link_points)
        # (L, K + 4): BPS distances, link centroid (link frame), scale.
        self.link_features = torch.cat([bps_encode(unit, self.bps_basis), centre, scale[:, None]], dim=-1)

        self._boxes = self._pack(prims, "box")
        self._spheres = self._pack(prims, "sphere")
        self._cylinders = self._pack(prims, "cylinder")
        if any(p.kind == "mesh" for ps in prims.values() for p in ps):
            raise ValueError(f"{assembly.name}: hand collision must be primitives (box/sphere/cylinder) for analytic SDFs")

    # --- construction helpers ---------------------------------------------------

    def _contact_candidates(self, prims: dict[str, list[Primitive]], contact, rng):
        if contact is None:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        cos_max = np.cos(np.radians(contact.max_angle_deg))
        points, links = [], []
        for name, direction in contact.links.items():
            if name not in prims:
                raise ValueError(f"contact link {name!r} has no collision geometry")
            pts, nrm = sample_link_surface(prims[name], 64 * contact.points_per_link, rng)
            d = np.asarray(direction) / np.linalg.norm(direction)
            facing = pts[nrm @ d >= cos_max]
            if len(facing) < contact.points_per_link:
                raise ValueError(f"contact link {name!r}: too little surface faces {direction}")
            points.append(facing[farthest_point_indices(facing, contact.points_per_link)])
            links += [self.link_names.index(name)] * contact.points_per_link
        return np.concatenate(points), np.asarray(links)

    def _pack(self, prims: dict[str, list[Primitive]], kind: str):
        sel = [(self.link_names.index(l), p) for l, ps in prims.items() for p in ps if p.kind == kind]
        if not sel:
            return None
        link_idx = torch.tensor([i for i, _ in sel], device=self.device)
        origin = torch.as_tensor(np.stack([p.origin for _, p in sel]), dtype=self.dtype, device=self.device)
        size = torch.as_tensor(np.array([p.size for _, p in sel]), dtype=self.dtype, device=self.device)
        return link_idx, origin, size

    # --- batched queries ----------------------------------------------------------

    @property
    def dof(self) -> int:
        return self.kinematics.dof

    @property
    def flexing(self) -> torch.Tensor:
        """(n,) bool: the finger-flexion joints (`flexing_joints`)."""
        home = torch.tensor(self.kinematics.assembly.home(), dtype=self.dtype, device=self.device)
        return flexing_joints(self.kinematics.lower, self.kinematics.upper, home)

    @property
    def flexing_joint_names(self) -> list[str]:
        return [n for n, f in zip(self.joint_names, self.flexing.tolist()) if f]

    def link_poses(self, q: torch.Tensor, wrist: torch.Tensor) -> torch.Tensor:
        """(B, L, 4, 4) poses of `link_names`, wrist (B, 4, 4) = pose of the hand root."""
        return self.kinematics.forward(q, wrist)[:, : len(self.link_names)]

    def fingertip_poses(self, q: torch.Tensor, wrist: torch.Tensor) -> torch.Tensor:
        return self.kinematics.forward(q, wrist)[:, len(self.link_names):]

    def surface_points(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, L * n, 3) hand surface samples in the frame of `poses`."""
        return _transform(poses, self.link_points).flatten(1, 2)

    def contact_candidates(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, C, 3) contact-candidate points (palmar surfaces)."""
        rot = poses[:, self.contact_links, :3, :3]
        return (rot @ self.contact_points[..., None]).squeeze(-1) + poses[:, self.contact_links, :3, 3]

    def signed_distance(self, points: torch.Tensor, poses: torch.Tensor, links: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N) signed distance from points (B, N, 3) to the hand, negative inside. Differentiable. `links`
        (L,) bool over `link_names`: the links whose shapes count (None: all; +inf where none counts)."""
        best = None
        for packed, fn in ((self._boxes, "box"), (self._spheres, "sphere"), (self._cylinders, "cylinder")):
            if packed is None:
                continue
            link_idx, origin, size = packed
            if links is not None:
                keep = links.to(link_idx.device)[link_idx]
                if not keep.any():
                    continue
                link_idx, origin, size = link_idx[keep], origin[keep], size[keep]
            prim_pose = poses[:, link_idx] @ origin  # (B, P, 4, 4) world <- primitive
            # world -> primitive: p_local = (p - t) R, one batched matmul over (B, P)
            local = (points[:, None] - prim_pose[:, :, None, :3, 3]) @ prim_pose[..., :3, :3]
            if fn == "box":
                d = box_sdf(local, size[None, :, None] / 2)
            elif fn == "sphere":
                d = sphere_sdf(local, size[None, :, None, 0])
            else:
                d = cylinder_sdf(local, size[None, :, None, 0], size[None, :, None, 1] / 2)
            d = d.amin(1)
            best = d if best is None else torch.minimum(best, d)
        return best if best is not None else torch.full(points.shape[:2], torch.inf, dtype=points.dtype, device=points.device)

    @torch.no_grad()
    def penetration_depth(self, q: torch.Tensor, wrist: torch.Tensor, points) -> np.ndarray:
        """(B,) the deepest of the points (N, 3; e.g. an object's surface) inside each hand (m, >= 0), from the
        hand's analytic signed distance, for joint vectors q (B, dof) and wrist poses (B, 4, 4)."""
        poses = self.link_poses(q, wrist)
        pts = torch.as_tensor(np.asarray(points, dtype=float).reshape(-1, 3), dtype=self.dtype, device=self.device)
        return (-self.signed_distance(pts.expand(len(q), -1, -1), poses)).clamp(min=0).amax(1).cpu().numpy()


class SelfPenetration:
    """E_spen of DexGraspNet: keypoints (4 spread points per link) of different, non-adjacent links closer
    than `margin`, summed per hand. Pairs on adjacent links, or within the margin already at the home
    configuration (structurally close, e.g. neighbouring MCP motors), do not count."""

    def __init__(self, hand: HandModel, margin: float = 0.02):
        self.margin = margin
        keys, owner = [], []
        for i in range(len(hand.link_names)):
            pts = hand.link_points[i].numpy()
            keys.append(pts[farthest_point_indices(pts, 4)])
            owner += [i] * 4
        self.keypoints = torch.as_tensor(np.concatenate(keys), dtype=hand.dtype)
        self.keypoint_link = torch.tensor(owner)
        adjacent = self._adjacent_links(hand)
        home = torch.tensor(hand.kinematics.assembly.home(), dtype=hand.dtype)
        rest = self.keypoints_at(hand.link_poses(home[None], torch.eye(4, dtype=hand.dtype)[None]))[0]
        close_at_rest = torch.cdist(rest, rest) < margin
        mask = torch.tensor([[la != lb and (la, lb) not in adjacent for lb in owner] for la in owner])
        self.pairs = torch.triu(mask & ~close_at_rest, diagonal=1)

    @staticmethod
    def _adjacent_links(hand: HandModel) -> set[tuple[int, int]]:
        names = hand.link_names
        out = set()
        for part in hand.kinematics.assembly.parts:
            for joint in part.joints.values():
                parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
                if parent in names and child in names:
                    a, b = names.index(parent), names.index(child)
                    out |= {(a, b), (b, a)}
        return out

    def keypoints_at(self, poses: torch.Tensor) -> torch.Tensor:
        """(B, K, 3) keypoints for link poses (B, L, 4, 4)."""
        link = self.keypoint_link
        return torch.einsum("bkij,kj->bki", poses[:, link, :3, :3], self.keypoints) + poses[:, link, :3, 3]

    def __call__(self, poses: torch.Tensor) -> torch.Tensor:
        keys = self.keypoints_at(poses)
        return ((self.margin - torch.cdist(keys, keys)).clamp(min=0) * self.pairs).sum((-1, -2))
