"""T(R,O) Grasp: the graph denoiser over link poses for one or several hands, and its training loss (paper
Sec. III-B/C). Sampling - the DDIM loop with palm-conditioned guidance - is the pipeline in
planner/grasp_models/sampling.py, apart from the network it drives (as diffusers keeps its schedulers and
pipelines apart from the models)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch
from torch import nn

from core.robots.hand_model import HandModel
from planner.grasp_models.patch_vqvae import PatchVQVAE
from planner.grasp_models.schedulers import DDPMScheduler, DiffusionSchedule, TimestepDraw
from planner.grasp_models.tro_denoiser import DenoiserConfig, DenoiserContext, TRODenoiser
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
    gamma_p: float = 1.0
    gamma_r: float = 1.0


@dataclass(frozen=True)
class PhysicsTerm:
    """Physics beside Eq. 15 (as DexGrasp Anything trains its diffusion model), at the denoised estimate of the
    batch's link poses and weighted by abar_t, since the estimate says little at high noise: the object points
    inside the hand (summed depth past `margin`, m) and, for the palmar points that touch the object in the
    batch's own grasp, their distance to it at the estimate (summed, m). Eq. 15 alone leaves the model a few
    millimetres off its data, and a few millimetres inside the object is where the model alone fails most; the
    penetration term alone backs the fingers off their contacts (Q1 and torque balance fall). Neither term, nor
    both, at any margin tried (2-4.5 mm) or at low noise only, lifted more in the twin pipeline than Eq. 15 alone
    (docs/benchmarks.md, "A physics term in training", "The penetration term revisited"): no shipped weights use them."""

    hand: HandModel
    clouds: torch.Tensor  # (B, N, 3) the batch's object points, object frame (m)
    link_poses: torch.Tensor  # (B, L, 4, 4) the batch's grasps
    penetration_weight: float
    contact_weight: float = 0.0
    margin: float = 0.002  # m left unpunished (TrainConfig.penetration_margin)
    contact_distance: float = 0.005  # m: a palmar point this near the cloud touches it
    links: torch.Tensor | None = None
    """(L,) bool: the links whose depth the penetration term counts (None: all), e.g. all but the fingertips,
    whose few millimetres into the object are the grasp's squeeze."""
    below: int | None = None
    """The terms at steps t < below only (None: every step): at higher noise the estimate is the mean of the
    grasps the object allows, not one of them, and pushing a mean out of the object backs every grasp off."""

    def __call__(self, estimate: torch.Tensor, abar: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """estimate (B, L, 4, 4) link poses, abar (B,) abar_t of their steps t (B,) -> the weighted terms, a scalar."""
        depth = (-self.hand.signed_distance(self.clouds, estimate, self.links) - self.margin).clamp(min=0).sum(-1)
        loss = self.penetration_weight * depth
        if self.contact_weight:
            with torch.no_grad():
                touching = torch.cdist(self.hand.contact_candidates(self.link_poses), self.clouds).amin(-1) < self.contact_distance
            gap = torch.cdist(self.hand.contact_candidates(estimate), self.clouds).amin(-1)
            loss = loss + self.contact_weight * (gap * touching).sum(-1)
        weight = abar if self.below is None else abar * (t < self.below)
        return (weight * loss).mean()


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

    def context(self, nodes: ObjectNodes, spec: HandGraphSpec) -> DenoiserContext:
        """What every denoising step of one sampling run shares: the object's tokens and the hand's link
        geometry (computed once per run rather than once per step)."""
        n = len(spec.link_names)
        return self.denoiser.context(nodes, spec.link_features[:n].to(nodes.centres).expand(len(nodes.centres), -1, -1))

    def predict_noise(self, psi_t: torch.Tensor, t: torch.Tensor, nodes: ObjectNodes, spec: HandGraphSpec,
                      context: DenoiserContext | None = None) -> torch.Tensor:
        """Noise on the hand's real links, psi_t (B, L_hand, 6); `context`: `self.context(nodes, spec)` when the
        caller keeps it across steps. The graph pads links to `max_links` with a mask, but a masked slot is
        only ever a masked attention source or a target nobody reads, so running the denoiser on the real
        links alone gives the same outputs for a fraction of the edge tensors
        (tests/test_tro.py::test_padding_is_masked checks the two agree)."""
        return self.denoise_step(psi_t, t, nodes.centres, self.context(nodes, spec) if context is None else context)

    def denoise_step(self, psi_t: torch.Tensor, t: torch.Tensor, centres: torch.Tensor,
                     context: DenoiserContext) -> torch.Tensor:
        """`predict_noise` given the run's context; centres (B, P, 3): the object's patch centres."""
        return self.denoiser(psi_t, t, context, None,  # edges from the noisy poses, Eq. 11
                             object_link_edges(psi_t, centres), link_link_edges(psi_t))

    def loss(self, nodes: ObjectNodes, link_poses: torch.Tensor, hand: str,
             generator: torch.Generator | None = None, physics: PhysicsTerm | None = None,
             timesteps: TimestepDraw = TimestepDraw()) -> torch.Tensor:
        """Eq. 15 on the hand's real links: link_poses (B, L_hand, 4, 4) in the object frame, noised to steps
        drawn by `timesteps`; plus `physics` at the denoised estimate (Eq. 14) when given."""
        spec = self.hands[hand]
        x0 = normalise_poses(link_poses, nodes)
        t = self.train_scheduler.sample_timesteps(len(x0), generator, timesteps).to(x0.device)
        noise = torch.randn(x0.shape, generator=generator).to(x0)
        x_t = self.train_scheduler.add_noise(x0, noise, t)
        predicted = self.predict_noise(x_t, t, nodes, spec)
        err = (predicted - noise).square()
        loss = self.config.gamma_p * err[..., :3].mean() + self.config.gamma_r * err[..., 3:].mean()
        if physics is None:
            return loss
        x0_hat = self.train_scheduler.predict_x0(x_t, predicted, t)
        return loss + physics(denormalise_poses(x0_hat, nodes), self.train_scheduler.abar.to(x0)[t], t)
