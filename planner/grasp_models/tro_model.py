"""T(R,O) Grasp: training loss and (conditioned) sampling over the graph
denoiser, for one or several hands (paper Sec. III-B/C).

Sampling returns link poses in the object frame; joints come from the batched
hand IK (core.robots.hand_ik).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from torch import nn

from planner.grasp_models.patch_vqvae import PatchVQVAE
from planner.grasp_models.schedulers import DDIMScheduler, DDPMScheduler, DiffusionSchedule
from planner.grasp_models.se3 import so3_exp
from planner.grasp_models.tro_denoiser import DenoiserConfig, TRODenoiser
from planner.grasp_models.tro_graph import (
    HandGraphSpec, ObjectNodes, denormalise_poses, link_link_edges, normalise_poses, object_link_edges, object_nodes,
)


@dataclass(frozen=True)
class TROConfig:
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    patches: int = 25
    neighbours: int = 32
    points: int = 512
    max_links: int = 25
    diffusion: DiffusionSchedule = field(default_factory=DiffusionSchedule)
    sampling_steps: int = 20  # M
    noise_scale: float = 0.2  # lambda
    gamma_p: float = 1.0
    gamma_r: float = 1.0
    guidance_strength: float = 0.5  # g_s
    condition_t: int = 583  # t*: noise matching a ~90 deg rotation error


class TROGraspModel(nn.Module):
    def __init__(self, config: TROConfig, hands: dict[str, HandGraphSpec], palm_links: dict[str, int],
                 patch_vqvae: PatchVQVAE | None = None):
        """`patch_vqvae`: a pretrained patch VQ-VAE whose frozen tokens are the patch features (the paper's
        design); None: the denoiser learns its patch encoder end to end (the ablation)."""
        super().__init__()
        self.config = config
        self.hands = hands
        self.palm_links = palm_links  # hand -> index of the palm in its link list
        self.patch_vqvae = None if patch_vqvae is None else patch_vqvae.eval().requires_grad_(False)
        self.denoiser = TRODenoiser(config.denoiser, patch_encoder=patch_vqvae is None)
        self.train_scheduler = DDPMScheduler(config.diffusion)

    def train(self, mode: bool = True) -> "TROGraspModel":
        super().train(mode)
        if self.patch_vqvae is not None:
            self.patch_vqvae.eval()  # frozen: no dead-code restarts while the grasp model trains
        return self

    def object_nodes(self, clouds: torch.Tensor) -> ObjectNodes:
        """Patch nodes of (B, N, 3) object clouds (with the VQ-VAE's tokens when there is one); computed once
        per cloud, reused by loss and sampling."""
        nodes = object_nodes(clouds, self.config.patches, self.config.neighbours)
        if self.patch_vqvae is None:
            return nodes
        with torch.no_grad():
            return replace(nodes, features=self.patch_vqvae.tokens(nodes, clouds))

    def _predict(self, psi_t: torch.Tensor, t: torch.Tensor, nodes: ObjectNodes, spec: HandGraphSpec) -> torch.Tensor:
        """Noise on the hand's real links, psi_t (B, L_hand, 6). The graph pads links to `max_links` with a
        mask, but a masked slot is only ever a masked attention source or a target nobody reads, so running
        the denoiser on the real links alone gives the same outputs for a fraction of the edge tensors
        (tests/test_tro.py::test_padding_is_masked checks the two agree)."""
        b, n = psi_t.shape[:2]
        return self.denoiser(
            psi_t, t, nodes, spec.link_features[:n].to(psi_t).expand(b, -1, -1), None,
            object_link_edges(psi_t, nodes.centres), link_link_edges(psi_t),  # edges from the noisy poses, Eq. 11
        )

    def loss(self, nodes: ObjectNodes, link_poses: torch.Tensor, hand: str,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """Eq. 15 on the hand's real links: link_poses (B, L_hand, 4, 4) in the object frame."""
        spec = self.hands[hand]
        x0 = normalise_poses(link_poses, nodes)
        t = self.train_scheduler.sample_timesteps(len(x0), generator).to(x0.device)
        noise = torch.randn(x0.shape, generator=generator).to(x0)
        err = (self._predict(self.train_scheduler.add_noise(x0, noise, t), t, nodes, spec) - noise).square()
        return (self.config.gamma_p * err[..., :3].mean() + self.config.gamma_r * err[..., 3:].mean())

    @torch.no_grad()
    def sample(self, nodes: ObjectNodes, hand: str, generator: torch.Generator | None = None,
               condition: torch.Tensor | None = None) -> torch.Tensor:
        """Link poses (B, L_hand, 4, 4) in the object frame.

        `condition` (B, L_hand, 4, 4): an initial hand status (e.g. the previous
        grasp in closed loop): sampling starts from it noised to t* and the palm
        orientation is guided towards it (Eq. 16-19)."""
        cfg, spec = self.config, self.hands[hand]
        ddim = DDIMScheduler(cfg.diffusion, cfg.sampling_steps, cfg.noise_scale)
        shape = (nodes.centres.shape[0], len(spec.link_names), 6)
        start, palm_target = 0, None
        if condition is None:
            x = torch.randn(shape, generator=generator).to(nodes.centres)
        else:
            start = ddim.start_index(cfg.condition_t)
            x0_init = normalise_poses(condition.to(nodes.centres), nodes)
            x = ddim.noise_to(x0_init, int(ddim.timesteps[start]), generator)
            palm_target = condition[:, self.palm_links[hand], :3, :3].to(nodes.centres)
        for i in range(start, len(ddim.timesteps)):
            t = int(ddim.timesteps[i])
            eps = self._predict(x, torch.full((shape[0],), t, device=x.device), nodes, spec)
            x0 = None
            if palm_target is not None:
                strength = cfg.guidance_strength * math.sin(0.5 * math.pi * (i + 1) / len(ddim.timesteps))
                x0 = self._guide(ddim.predict_x0(x, eps, t), palm_target, self.palm_links[hand], strength)
                eps = ddim.eps_from_x0(x, x0, t)
            x = ddim.step(x, eps, i, generator, x0=x0)
        return denormalise_poses(x, nodes)

    @staticmethod
    def _guide(x0: torch.Tensor, palm_target: torch.Tensor, palm: int, strength: float) -> torch.Tensor:
        """Eq. 17-18: one gradient step of the SO(3) geodesic distance of the palm."""
        with torch.enable_grad():
            x0 = x0.detach().requires_grad_()
            rot = so3_exp(x0[:, palm, 3:])
            cos = ((palm_target @ rot.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
            geodesic = torch.acos(cos.clamp(-1 + 1e-6, 1 - 1e-6)).sum()
            (grad,) = torch.autograd.grad(geodesic, x0)
        return (x0 - strength * grad).detach()
