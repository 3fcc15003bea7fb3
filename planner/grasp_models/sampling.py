"""Sampling T(R,O) grasps: the DDIM loop over a trained model, from noise or from an initial hand status
noised to t* with the palm orientation guided towards it (paper Sec. III-C, Eq. 16-19). The scheduler is
built once per sampler; the model only predicts noise."""

from __future__ import annotations

import math

import torch

from planner.grasp_models.config import SamplingConfig
from planner.grasp_models.schedulers import DDIMScheduler
from planner.grasp_models.se3 import so3_exp
from planner.grasp_models.tro_graph import ObjectNodes, denormalise_poses, normalise_poses
from planner.grasp_models.tro_model import TROGraspModel


class TROSampler:
    def __init__(self, model: TROGraspModel, config: SamplingConfig = SamplingConfig()):
        self.model, self.config = model, config
        self.scheduler = DDIMScheduler(model.config.diffusion, config.steps, config.noise_scale)
        self.condition_scheduler = DDIMScheduler(model.config.diffusion, config.condition_steps, config.noise_scale)

    @torch.no_grad()
    def __call__(self, nodes: ObjectNodes, hand: str, generator: torch.Generator | None = None,
                 condition: torch.Tensor | None = None) -> torch.Tensor:
        """Link poses (B, L_hand, 4, 4) in the object frame.

        `condition` (B, L_hand, 4, 4): an initial hand status (e.g. the previous grasp in closed loop):
        sampling starts from it noised to t* and the palm orientation is guided towards it."""
        cfg, model = self.config, self.model
        ddim = self.scheduler if condition is None else self.condition_scheduler
        spec, palm = model.hands[hand], model.palm_links[hand]
        shape = (nodes.centres.shape[0], len(spec.link_names), 6)
        start, palm_target = 0, None
        if condition is None:
            x = torch.randn(shape, generator=generator).to(nodes.centres)
        else:
            start = ddim.start_index(cfg.condition_t)
            x0_init = normalise_poses(condition.to(nodes.centres), nodes)
            x = ddim.noise_to(x0_init, int(ddim.timesteps[start]), generator)
            palm_target = condition[:, palm, :3, :3].to(nodes.centres)
        for i in range(start, len(ddim.timesteps)):
            t = int(ddim.timesteps[i])
            eps = model.predict_noise(x, torch.full((shape[0],), t, device=x.device), nodes, spec)
            x0 = None
            if palm_target is not None:
                strength = cfg.guidance_strength * math.sin(0.5 * math.pi * (i + 1) / len(ddim.timesteps))
                x0 = palm_guidance(ddim.predict_x0(x, eps, t), palm_target, palm, strength)
                eps = ddim.eps_from_x0(x, x0, t)
            x = ddim.step(x, eps, i, generator, x0=x0)
        return denormalise_poses(x, nodes)


def palm_guidance(x0: torch.Tensor, palm_target: torch.Tensor, palm: int, strength: float) -> torch.Tensor:
    """Eq. 17-18: one gradient step of the SO(3) geodesic distance of the palm."""
    with torch.enable_grad():
        x0 = x0.detach().requires_grad_()
        rot = so3_exp(x0[:, palm, 3:])
        cos = ((palm_target @ rot.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
        geodesic = torch.acos(cos.clamp(-1 + 1e-6, 1 - 1e-6)).sum()
        (grad,) = torch.autograd.grad(geodesic, x0)
    return (x0 - strength * grad).detach()
