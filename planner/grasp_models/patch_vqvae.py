"""The patch VQ-VAE behind T(R,O)'s object tokens (paper Sec. III-A): a PointNet++
set abstraction encodes the normalised object cloud onto the graph's patch
centres, each patch feature is quantised as a few codes of one shared codebook,
and a decoder rebuilds each patch's points (Chamfer loss). Pretrained on the
project's objects, then frozen: the grasp model reads its quantised features
instead of learning a patch encoder end to end (the ablation).

Paper's sizes: set abstraction 512 -> 256 -> 128 -> 25 centres, 64-d patch
features as 4 codes of 16 dimensions from a 1024-entry codebook.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from core.pointcloud import farthest_points, gather_points
from planner.grasp_models.tro_denoiser import mlp
from planner.grasp_models.tro_graph import ObjectNodes


@dataclass(frozen=True)
class PatchVQVAEConfig:
    levels: tuple[int, int] = (256, 128)
    """Set-abstraction centres before the graph's patch centres."""
    neighbours: int = 16
    feature_dim: int = 64
    codes_per_patch: int = 4
    codebook_size: int = 1024
    decoded_points: int = 32
    """Points decoded per patch (the graph's patches hold this many neighbours)."""
    commitment: float = 0.25
    dead_after: int = 200
    """Training steps a codeword may go unused before it is restarted on an encoder output."""

    @classmethod
    def from_dict(cls, values: dict) -> "PatchVQVAEConfig":
        return cls(**{**values, "levels": tuple(values["levels"])})


def _group(points: torch.Tensor, features: torch.Tensor | None, centres: torch.Tensor, k: int) -> torch.Tensor:
    """The k nearest points of each centre as (B, M, k, 3 + F): offsets from the centre, scaled by 4 (a
    neighbourhood spans about a quarter of the unit ball), then the points' features."""
    knn = torch.cdist(centres, points).topk(k, largest=False).indices  # (B, M, k)
    offsets = (gather_points(points, knn.flatten(1)).view(*knn.shape, 3) - centres[:, :, None]) * 4.0
    if features is None:
        return offsets
    return torch.cat([offsets, gather_points(features, knn.flatten(1)).view(*knn.shape, features.shape[-1])], -1)


class SetAbstraction(nn.Module):
    """PointNet++'s set abstraction: a shared MLP over each centre's neighbours, max-pooled."""

    def __init__(self, in_dim: int, out_dim: int, k: int):
        super().__init__()
        self.k = k
        self.net = mlp([3 + in_dim, out_dim, out_dim])

    def forward(self, points, features, centres):
        return self.net(_group(points, features, centres, self.k)).amax(-2)


class PatchVQVAE(nn.Module):
    def __init__(self, config: PatchVQVAEConfig = PatchVQVAEConfig()):
        super().__init__()
        self.config = c = config
        if c.feature_dim % c.codes_per_patch:
            raise ValueError(f"feature_dim {c.feature_dim} does not split into {c.codes_per_patch} codes")
        self.code_dim = c.feature_dim // c.codes_per_patch
        self.sa = nn.ModuleList([SetAbstraction(0, 64, c.neighbours), SetAbstraction(64, 128, c.neighbours),
                                 SetAbstraction(128, c.feature_dim, c.neighbours)])
        self.codebook = nn.Parameter(torch.randn(c.codebook_size, self.code_dim) * 0.1)
        self.decoder = mlp([3 + c.feature_dim, 256, 256, 3 * c.decoded_points])
        self.register_buffer("unused_steps", torch.zeros(c.codebook_size, dtype=torch.long))

    def encode(self, nodes: ObjectNodes, clouds: torch.Tensor) -> torch.Tensor:
        """Continuous patch features (B, P, F) at the graph's patch centres of the object clouds (B, N, 3),
        object frame, m (normalised here as the graph normalises them)."""
        points, features = (clouds - nodes.offset[:, None]) / nodes.scale[:, None, None], None
        for level, sa in zip(self.config.levels, self.sa):
            centres = gather_points(points, farthest_points(points.detach(), level))
            points, features = centres, sa(points, features, centres)
        return self.sa[-1](points, features, nodes.centres)

    def quantise(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z (B, P, F) -> quantised features (straight-through gradient) and codeword indices (B, P, codes)."""
        flat = z.reshape(-1, self.code_dim)
        index = torch.cdist(flat, self.codebook).argmin(-1)
        q = self.codebook[index].view_as(z)
        return z + (q - z).detach(), index.view(*z.shape[:2], -1)

    def tokens(self, nodes: ObjectNodes, clouds: torch.Tensor) -> torch.Tensor:
        """The frozen object tokens the grasp model reads: quantised features (B, P, F)."""
        return self.quantise(self.encode(nodes, clouds))[0]

    def decode(self, nodes: ObjectNodes, features: torch.Tensor) -> torch.Tensor:
        """(B, P, F) -> each patch's points relative to its centre (B, P, decoded_points, 3), normalised units."""
        out = self.decoder(torch.cat([nodes.centres, features], -1))
        return out.view(*features.shape[:2], self.config.decoded_points, 3) / 4.0

    def loss(self, nodes: ObjectNodes, clouds: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Chamfer of the decoded patches against the graph's patches, plus the VQ codebook and commitment
        terms; restarts dead codewords (training only)."""
        z = self.encode(nodes, clouds)
        q, index = self.quantise(z)
        codes = self.codebook[index.flatten()].view_as(z)
        vq = (codes - z.detach()).square().mean() + self.config.commitment * (z - codes.detach()).square().mean()
        decoded = self.decode(nodes, q)
        d = torch.cdist(decoded.flatten(0, 1), nodes.patches.flatten(0, 1)).square()
        chamfer = d.amin(-1).mean() + d.amin(-2).mean()
        if self.training:
            self._restart_dead(z.detach().reshape(-1, self.code_dim), index)
        used = index.unique().numel() / self.config.codebook_size
        return chamfer + vq, {"chamfer": chamfer.item(), "vq": vq.item(), "codes_used": used}

    @torch.no_grad()
    def _restart_dead(self, z: torch.Tensor, index: torch.Tensor) -> None:
        """Codewords no encoder output picked for `dead_after` steps move onto random encoder outputs: without
        it most of the codebook never trains and the tokens collapse onto a few codes."""
        hit = torch.zeros_like(self.unused_steps, dtype=torch.bool)
        hit[index.flatten()] = True
        self.unused_steps[hit] = 0
        self.unused_steps[~hit] += 1
        dead = (self.unused_steps > self.config.dead_after).nonzero().squeeze(-1)
        if len(dead):
            pick = torch.randint(len(z), (len(dead),), device=z.device)
            self.codebook.data[dead] = z[pick] + 0.01 * torch.randn_like(z[pick])
            self.unused_steps[dead] = 0


def save_patch_vqvae(model: PatchVQVAE, path: Path, metadata: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    meta = {"kind": json.dumps("patch_vqvae"), "vqvae": json.dumps(asdict(model.config)),
            **{k: json.dumps(v) for k, v in metadata.items()}}
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def load_patch_vqvae(path: Path) -> PatchVQVAE:
    """A pretrained patch VQ-VAE, frozen (eval mode, no gradients)."""
    from safetensors import safe_open

    if not Path(path).is_file():
        raise FileNotFoundError(f"patch VQ-VAE not found: {path}; pretrain one with `deploy train patches`")
    with safe_open(str(path), framework="pt") as f:
        meta = {k: json.loads(v) for k, v in (f.metadata() or {}).items()}
    if meta.get("kind") != "patch_vqvae":
        raise ValueError(f"{path}: not a patch VQ-VAE checkpoint")
    model = PatchVQVAE(PatchVQVAEConfig.from_dict(meta["vqvae"]))
    model.load_state_dict(load_file(str(path)))
    return model.eval().requires_grad_(False)
