"""Sampling T(R,O) grasps: the DDIM loop over a trained model, from noise or from an initial hand status
noised to t* with the palm orientation guided towards it (paper Sec. III-C, Eq. 16-19). The scheduler is
built once per sampler; the model only predicts noise.

At the batch sizes sampling runs (1-16 grasps) a denoising step is bound by the per-op overhead of its ~90
small layers, not by arithmetic, so the sampler runs the model's step through a graph traced once per input
shape (`torch.jit.trace`: the same operations on the model's own parameters, executed without Python in
between; about half the time of the eager step). torch.compile would fuse more but needs a C++ toolchain
and tens of seconds to compile at start-up, which a lab PC running the graph should not need; 2.13 marks
the tracer deprecated, not removed. The palm guidance's gradient runs through a
graph recorded with its backward (planner.grasp_models.recording): 0.36 instead
of 0.9 ms a step."""

from __future__ import annotations

import functools
import math
import warnings

import torch

from planner.grasp_models.config import SamplingConfig
from planner.grasp_models.recording import record, shape_key
from planner.grasp_models.schedulers import DDIMScheduler
from planner.grasp_models.se3 import so3_exp
from planner.grasp_models.tro_denoiser import DenoiserContext
from planner.grasp_models.tro_graph import ObjectNodes, denormalise_poses, normalise_poses
from planner.grasp_models.tro_model import TROGraspModel


class TROSampler:
    def __init__(self, model: TROGraspModel, config: SamplingConfig = SamplingConfig()):
        self.model, self.config = model, config
        self.scheduler = DDIMScheduler(model.config.diffusion, config.steps, config.noise_scale)
        self.condition_scheduler = DDIMScheduler(model.config.diffusion, config.condition_steps, config.noise_scale)
        self._traced: dict[tuple, torch.jit.ScriptModule] = {}
        self._guidance: dict[tuple, torch.jit.ScriptModule] = {}

    def predict_noise(self, x: torch.Tensor, t: torch.Tensor, nodes: ObjectNodes,
                      context: DenoiserContext) -> torch.Tensor:
        """`model.predict_noise` through the graph traced for these shapes (traced on first use)."""
        key = (tuple(x.shape), tuple(nodes.centres.shape), x.dtype)
        inputs = (x, t, nodes.centres, context.objects, context.link_geometry,
                  *(p for pair in context.sources for p in pair))
        if key not in self._traced:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # see the module's docstring
                self._traced[key] = torch.jit.trace(_DenoiseStep(self.model), inputs, check_trace=False)
        return self._traced[key](*inputs)

    def palm_gradient(self, x0: torch.Tensor, palm_target: torch.Tensor, palm: int) -> torch.Tensor:
        """`palm_distance_gradient` through the graph recorded for these shapes (planner.grasp_models.recording;
        recorded on first use)."""
        key = (shape_key((x0, palm_target)), palm)
        if key not in self._guidance:
            self._guidance[key] = record(functools.partial(palm_distance_gradient, palm=palm), (x0, palm_target))
        return self._guidance[key](x0, palm_target)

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
        context = model.context(nodes, spec)
        for i in range(start, len(ddim.timesteps)):
            t = int(ddim.timesteps[i])
            eps = self.predict_noise(x, torch.full((shape[0],), t, device=x.device), nodes, context)
            x0 = None
            if palm_target is not None:
                strength = cfg.guidance_strength * math.sin(0.5 * math.pi * (i + 1) / len(ddim.timesteps))
                x0 = ddim.predict_x0(x, eps, t)
                x0 = x0 - strength * self.palm_gradient(x0, palm_target, palm)  # Eq. 17-18: one gradient step
                eps = ddim.eps_from_x0(x, x0, t)
            x = ddim.step(x, eps, i, generator, x0=x0)
        return denormalise_poses(x, nodes)


class _DenoiseStep(torch.nn.Module):
    """`TROGraspModel.denoise_step` over flat tensors, the form a trace takes (a module, so that the trace
    reads the model's parameters rather than copies of them)."""

    def __init__(self, model: TROGraspModel):
        super().__init__()
        self.model = model

    def forward(self, x, t, centres, objects, link_geometry, *sources):
        pairs = tuple(zip(sources[::2], sources[1::2]))
        return self.model.denoise_step(x, t, centres, DenoiserContext(objects, pairs, link_geometry))


def palm_distance_gradient(x0: torch.Tensor, palm_target: torch.Tensor, palm: int) -> torch.Tensor:
    """Eq. 17-18's gradient: of the SO(3) geodesic distance of the palm (link `palm` of x0, (B, L, 6)) to
    `palm_target` (B, 3, 3), with respect to x0."""
    with torch.enable_grad():
        x0 = x0.detach().requires_grad_()
        rot = so3_exp(x0[:, palm, 3:])
        cos = ((palm_target @ rot.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
        geodesic = torch.acos(cos.clamp(-1 + 1e-6, 1 - 1e-6)).sum()
        (grad,) = torch.autograd.grad(geodesic, x0)
    return grad
