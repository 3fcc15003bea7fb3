"""The T(R,O) graph denoiser epsilon_theta(G_t, t) (paper Sec. III-B, Eq. 12).

Tokens for object nodes, link nodes and both edge sets, plus a timestep
embedding; a stack of layers, each with object->robot and robot<->robot
attention that update link nodes and edges; an output head over all layers'
link features predicting the noise on link pose vectors.

Cost lives in the edge tensors (B x L x P x width). Eq. 12's value projection
h_V(concat(x_tgt, x_src, E)) is one linear map, so it is computed as
W_t x_tgt + W_s x_src + W_e E: the node terms once per node, broadcast-added to
the (narrower) projected edges, instead of projecting every concatenated edge.

Sampling calls the denoiser many times on one object: what depends only on the
object and the hand (the object tokens, the object->robot keys and source
values of every layer, the links' geometry tokens) is computed once per call
of the sampler (`TRODenoiser.context`) and only the link side runs per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from planner.grasp_models.tro_graph import ObjectNodes


@dataclass(frozen=True)
class DenoiserConfig:
    width: int = 128
    edge_width: int = 32
    layers: int = 4
    heads: int = 4
    link_feature_dim: int = 128  # 124 BPS + centroid (3) + scale (1)
    patch_feature_dim: int = 64

    @classmethod
    def preset(cls, name: str) -> "DenoiserConfig":
        presets = {
            "cpu": cls(),  # sized for training on 2 CPU cores
            "cpu_deep": cls(layers=6),  # the cpu width at the authors' depth: grown from a trained "cpu" model
            "paper": cls(width=384, edge_width=96, layers=6, heads=12),  # the authors' width/depth/heads
            "tiny": cls(width=32, edge_width=16, layers=2, heads=2),  # tests
        }
        if name not in presets:
            raise ValueError(f"unknown denoiser preset {name!r}; known: {sorted(presets)}")
        return presets[name]


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


def mlp(dims: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), nn.SiLU()]
    return nn.Sequential(*layers[:-1])


class PatchEncoder(nn.Module):
    """End-to-end patch features: a shared point MLP and max-pool per patch
    (the ablation of the paper's frozen, pretrained VQ-VAE encoder)."""

    def __init__(self, out_dim: int):
        super().__init__()
        self.net = mlp([3, 64, 128, out_dim])

    def forward(self, patches: torch.Tensor) -> torch.Tensor:  # (B, P, k, 3) -> (B, P, F)
        return self.net(patches * 4.0).amax(-2)  # patches span ~1/4 of the unit ball: rescale


@dataclass(frozen=True)
class DenoiserContext:
    """What a denoising step needs of the object and the hand that does not change between steps."""

    objects: torch.Tensor  # (B, P, W) object tokens
    sources: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    """Per layer, the object->robot attention's keys (B, P, H, W/H) and source values (B, 1, P, W)."""
    link_geometry: torch.Tensor  # (B, L, W) b_i, Eq. 3


class GraphAttention(nn.Module):
    """Eq. 12 for one (target, source, edge) triple, with the factorised value projection."""

    def __init__(self, width: int, edge_width: int, heads: int, update_edges: bool = True):
        super().__init__()
        self.heads, self.head_dim = heads, width // heads
        self.update_edges = update_edges
        self.q = nn.Linear(width, width)
        self.k = nn.Linear(width, width)
        self.v_tgt = nn.Linear(width, width)
        self.v_src = nn.Linear(width, width, bias=False)
        self.v_edge = nn.Linear(edge_width, width, bias=False)
        self.node_norm = nn.LayerNorm(width)
        self.node_mlp = mlp([width, 2 * width, width])
        if update_edges:  # the last layer's edges feed nothing: no parameters, no compute
            self.edge_norm = nn.LayerNorm(edge_width)
            self.v_to_edge = nn.Linear(width, edge_width)  # edges stay narrow: project V before the edge MLP
            self.edge_mlp = mlp([2 * edge_width, 2 * edge_width, edge_width])

    def project_source(self, x_src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, Ns, W) source nodes -> their keys (B, Ns, H, W/H) and value terms (B, 1, Ns, W)."""
        b, ns = x_src.shape[:2]
        return self.k(x_src).view(b, ns, self.heads, self.head_dim), self.v_src(x_src)[:, None]

    def forward(self, x_tgt, x_src, edges, src_mask=None, source=None):
        """`source`: `project_source(x_src)` when it is already known (x_src is then not read)."""
        b, nt = x_tgt.shape[:2]
        h, dh = self.heads, self.head_dim
        k, v_src = self.project_source(x_src) if source is None else source
        ns = k.shape[1]
        q = self.q(x_tgt).view(b, nt, h, dh)
        v = self.v_tgt(x_tgt)[:, :, None] + v_src + self.v_edge(edges)  # (B, Nt, Ns, W)
        logits = torch.einsum("bthd,bshd->bhts", q, k) / math.sqrt(dh)
        if src_mask is not None:
            logits = logits.masked_fill(~src_mask[:, None, None, :], float("-inf"))
        weights = logits.softmax(-1)  # (B, H, Nt, Ns)
        attended = torch.einsum("bhts,btshd->bthd", weights, v.view(b, nt, ns, h, dh)).reshape(b, nt, -1)
        x_tgt = x_tgt + self.node_mlp(self.node_norm(x_tgt + attended))
        if self.update_edges:
            edges = edges + self.edge_mlp(torch.cat([self.v_to_edge(v), self.edge_norm(edges)], dim=-1))
        return x_tgt, edges


class DenoiserLayer(nn.Module):
    def __init__(self, cfg: DenoiserConfig, last: bool = False):
        super().__init__()
        self.object_robot = GraphAttention(cfg.width, cfg.edge_width, cfg.heads, update_edges=not last)
        self.robot_robot = GraphAttention(cfg.width, cfg.edge_width, cfg.heads, update_edges=not last)

    def forward(self, links, object_source, e_or, e_rr, link_mask):
        """`object_source`: the object tokens projected by `object_robot.project_source`."""
        links, e_or = self.object_robot(links, None, e_or, source=object_source)
        links, e_rr = self.robot_robot(links, links, e_rr, link_mask)
        return links, e_or, e_rr


class TRODenoiser(nn.Module):
    """Predicts the noise on link pose vectors (B, L, 6) from the noisy graph."""

    def __init__(self, cfg: DenoiserConfig = DenoiserConfig(), patch_encoder: bool = True):
        """`patch_encoder` False: patch features come with the object nodes (a frozen, pretrained encoder)."""
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.patch_encoder = PatchEncoder(cfg.patch_feature_dim) if patch_encoder else None
        self.object_token = mlp([3 + 1 + cfg.patch_feature_dim, w, w])
        self.link_geometry = mlp([cfg.link_feature_dim, w, w])  # b_i, Eq. 3
        self.link_token = mlp([6 + w, w, w])  # concat(psi_t, b_i), Eq. 10
        self.time = mlp([w, w, w])
        self.edge_or = mlp([6, cfg.edge_width, cfg.edge_width])
        self.edge_rr = mlp([6, cfg.edge_width, cfg.edge_width])
        self.layers = nn.ModuleList(DenoiserLayer(cfg, last=i == cfg.layers - 1) for i in range(cfg.layers))
        self.head = mlp([w * cfg.layers, w, 6])

    def context(self, nodes: ObjectNodes, link_features: torch.Tensor) -> DenoiserContext:
        """The step-invariant part of the graph: nodes, the object's patch nodes; link_features (B, L, F)."""
        if (nodes.features is None) != (self.patch_encoder is not None):
            raise ValueError("patch features must come either from the object nodes (a pretrained encoder) "
                             "or from the denoiser's own patch encoder")
        feats = self.patch_encoder(nodes.patches) if nodes.features is None else nodes.features
        centres = nodes.centres
        obj = self.object_token(torch.cat([centres, nodes.scale[:, None, None].expand(-1, centres.shape[1], 1), feats], -1))
        sources = tuple(layer.object_robot.project_source(obj) for layer in self.layers)
        return DenoiserContext(obj, sources, self.link_geometry(link_features))

    def forward(self, psi_t, t, context: DenoiserContext, link_mask, e_or, e_rr):
        """psi_t (B, L, 6); t (B,); context: `self.context(...)` of the object and the hand; link_mask (B, L)
        for links padded to a common count, or None when every link is real; edges (B, L, P, 6), (B, L, L, 6)."""
        links = self.link_token(torch.cat([psi_t, context.link_geometry], -1))
        links = links + self.time(timestep_embedding(t, self.cfg.width))[:, None]
        e_or, e_rr = self.edge_or(e_or), self.edge_rr(e_rr)
        outputs = []
        for layer, source in zip(self.layers, context.sources):
            links, e_or, e_rr = layer(links, source, e_or, e_rr, link_mask)
            outputs.append(links)
        eps = self.head(torch.cat(outputs, dim=-1))
        return eps if link_mask is None else eps * link_mask[..., None]


def grown_state(shallow: dict[str, torch.Tensor], deep: TRODenoiser) -> dict[str, torch.Tensor]:
    """A shallower trained denoiser's weights (`shallow`, a state dict of the same width) laid into `deep`'s
    layers so that `deep` computes what the shallow one did: its first layers are the trained ones, each layer
    past them adds a zero residual (node and edge MLPs' last linear zeroed), the trained last layer's new
    edge update adds zero too, and the head reads the added layers' outputs with zero weights. Training then
    grows the added depth from the trained function rather than from noise."""
    state = {k: v.clone() for k, v in deep.state_dict().items()}
    layers = 1 + max(int(k.split(".")[1]) for k in shallow if k.startswith("layers."))
    if layers >= deep.cfg.layers:
        raise ValueError(f"a {layers}-layer denoiser does not grow into {deep.cfg.layers} layers")
    unknown = [k for k in shallow if k not in state]
    mismatched = [k for k in shallow if k in state and k != "head.0.weight" and shallow[k].shape != state[k].shape]
    if unknown or mismatched:
        raise ValueError(f"the shallower denoiser does not match this one's width: {(unknown + mismatched)[:3]}")
    for key, value in shallow.items():
        if key != "head.0.weight":
            state[key] = value.clone()
    zeroed = [f"layers.{i}.{a}.node_mlp.2" for i in range(layers, deep.cfg.layers)
              for a in ("object_robot", "robot_robot")]
    zeroed += [f"layers.{i}.{a}.edge_mlp.2" for i in range(layers - 1, deep.cfg.layers - 1)
               for a in ("object_robot", "robot_robot")]
    for prefix in zeroed:
        state[f"{prefix}.weight"].zero_()
        state[f"{prefix}.bias"].zero_()
    head = torch.zeros_like(state["head.0.weight"])
    head[:, :shallow["head.0.weight"].shape[1]] = shallow["head.0.weight"]
    state["head.0.weight"] = head
    return state
