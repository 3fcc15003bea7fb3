"""The T(R,O) graph (paper Sec. III-A): object patch nodes, link nodes, and
edges that are the relative transforms between them, recomputed from the
(noisy) link poses whenever they change.

Units: the object cloud is centred on its centroid and divided by its radius
(max distance to the centroid); link translations use the same normalisation,
so the graph is scale-free. Links are zero-padded to `max_links` with a mask,
so one model serves several hands.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from core.pointcloud import farthest_points, gather_points
from planner.grasp_models.se3 import pose_to_vector, so3_exp, so3_log, vector_to_pose


@dataclass
class ObjectNodes:
    centres: torch.Tensor  # (B, P, 3) patch centres, normalised object frame
    patches: torch.Tensor  # (B, P, k, 3) patch points relative to their centre
    scale: torch.Tensor  # (B,) object radius (m)
    offset: torch.Tensor  # (B, 3) object centroid in the object frame (m)
    features: torch.Tensor | None = None
    """(B, P, F) patch features from a frozen, pretrained encoder (the patch VQ-VAE's tokens); None: the
    denoiser encodes the patches itself (end to end)."""


def object_nodes(clouds: torch.Tensor, patches: int = 25, neighbours: int = 32) -> ObjectNodes:
    """(B, N, 3) object clouds (object frame, m) -> patch nodes by FPS + kNN."""
    offset = clouds.mean(1)
    centred = clouds - offset[:, None]
    scale = centred.norm(dim=-1).amax(1).clamp(min=1e-6)
    unit = centred / scale[:, None, None]
    centres = gather_points(unit, farthest_points(unit.detach(), patches))
    knn = torch.cdist(centres, unit).topk(neighbours, largest=False).indices  # (B, P, k)
    groups = gather_points(unit, knn.flatten(1)).view(*knn.shape, 3) - centres[:, :, None]
    return ObjectNodes(centres, groups, scale, offset)


def normalise_poses(link_poses: torch.Tensor, nodes: ObjectNodes) -> torch.Tensor:
    """(B, L, 4, 4) link poses (object frame, m) -> (B, L, 6) pose vectors in graph units."""
    psi = pose_to_vector(link_poses)
    return torch.cat([(psi[..., :3] - nodes.offset[:, None]) / nodes.scale[:, None, None], psi[..., 3:]], dim=-1)


def denormalise_poses(psi: torch.Tensor, nodes: ObjectNodes) -> torch.Tensor:
    """(B, L, 6) graph-unit pose vectors -> (B, L, 4, 4) link poses (object frame, m)."""
    metric = torch.cat([psi[..., :3] * nodes.scale[:, None, None] + nodes.offset[:, None], psi[..., 3:]], dim=-1)
    return vector_to_pose(metric)


def object_link_edges(psi: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """E^OR (B, L, P, 6): log(T_i^O^-1 T_j^R) with patch rotations = identity (Eq. 5-6)."""
    translation = psi[:, :, None, :3] - centres[:, None]
    return torch.cat([translation, psi[:, :, None, 3:].expand(-1, -1, centres.shape[1], -1)], dim=-1)


def link_link_edges(psi: torch.Tensor) -> torch.Tensor:
    """E^RR (B, L, L, 6): log(T_j^-1 T_k) for every ordered link pair (complete graph)."""
    rot = so3_exp(psi[..., 3:])  # once per link, not once per pair
    rot_t = rot.transpose(-1, -2)[:, :, None]  # (B, L, 1, 3, 3): R_j^T
    t = (rot_t @ (psi[:, None, :, :3] - psi[:, :, None, :3])[..., None]).squeeze(-1)
    return torch.cat([t, so3_log(rot_t @ rot[:, None])], dim=-1)


@dataclass(frozen=True)
class HandGraphSpec:
    """What the graph needs of one hand: its links' geometry features and mask."""

    name: str
    link_names: tuple[str, ...]
    link_features: torch.Tensor  # (max_links, F) BPS + centroid + scale, zero-padded
    mask: torch.Tensor  # (max_links,) bool, True for real links

    @classmethod
    def from_hand_model(cls, name: str, hand, max_links: int) -> "HandGraphSpec":
        feats = hand.link_features.float()
        if len(feats) > max_links:
            raise ValueError(f"{name} has {len(feats)} links; the graph holds {max_links}")
        padded = torch.zeros(max_links, feats.shape[1])
        padded[: len(feats)] = feats
        mask = torch.zeros(max_links, dtype=torch.bool)
        mask[: len(feats)] = True
        return cls(name, tuple(hand.link_names), padded, mask)

    def pad(self, link_values: torch.Tensor) -> torch.Tensor:
        """(B, L_hand, ...) -> (B, max_links, ...) zero-padded."""
        out = link_values.new_zeros(link_values.shape[0], len(self.mask), *link_values.shape[2:])
        out[:, : len(self.link_names)] = link_values
        return out
