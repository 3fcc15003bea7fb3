"""Noise schedulers, kept apart from the networks they drive (as in diffusers).

DDPM training (T = 1000, linear betas 1e-4 .. 0.02) and DDIM sampling with M
steps and stochasticity lambda (T(R,O) Eq. 13-14), plus the partial noising to
an intermediate step t* that conditioned sampling starts from (Eq. 16).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DiffusionSchedule:
    steps: int = 1000
    beta_start: float = 1e-4
    beta_end: float = 0.02

    def alphas_cumprod(self, dtype=torch.float64) -> torch.Tensor:
        betas = torch.linspace(self.beta_start, self.beta_end, self.steps, dtype=torch.float64)
        return torch.cumprod(1 - betas, 0).to(dtype)


@dataclass(frozen=True)
class TimestepDraw:
    """The training steps a batch is noised to: uniform over [0, T) (DDPM, the paper's Eq. 15), or with a
    share `low_share` of the batch drawn from the low-noise steps [0, low_below), where DDIM's last steps
    place the fingers to the millimetre (uniform draws give t < 100 to one sample in ten)."""

    low_share: float = 0.0
    low_below: int = 200

    def __post_init__(self):
        if not 0.0 <= self.low_share <= 1.0:
            raise ValueError(f"low_share must be in [0, 1], got {self.low_share}")
        if self.low_below < 1:
            raise ValueError(f"low_below must be >= 1, got {self.low_below}")


class DDPMScheduler:
    """Training side: q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I), t in [0, T)."""

    def __init__(self, schedule: DiffusionSchedule = DiffusionSchedule()):
        self.schedule = schedule
        self.abar = schedule.alphas_cumprod()

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None,
                         draw: TimestepDraw = TimestepDraw()) -> torch.Tensor:
        t = torch.randint(0, self.schedule.steps, (batch,), generator=generator)
        if draw.low_share == 0.0:
            return t
        low = torch.rand(batch, generator=generator) < draw.low_share
        return torch.where(low, torch.randint(0, min(draw.low_below, self.schedule.steps), (batch,), generator=generator), t)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        abar = self.abar.to(x0)[t].reshape(-1, *([1] * (x0.ndim - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def predict_x0(self, x_t: torch.Tensor, eps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The clean state that noise `eps` at steps t (B,) leaves as x_t (Eq. 14, batched): add_noise inverted."""
        abar = self.abar.to(x_t)[t].reshape(-1, *([1] * (x_t.ndim - 1)))
        return (x_t - (1 - abar).sqrt() * eps) / abar.sqrt()


class DDIMScheduler:
    """Sampling side: M timesteps evenly spaced over [0, T), descending."""

    def __init__(self, schedule: DiffusionSchedule = DiffusionSchedule(), steps: int = 20, noise_scale: float = 0.2):
        self.schedule, self.noise_scale = schedule, noise_scale
        self.abar = schedule.alphas_cumprod()
        stride = schedule.steps // steps
        self.timesteps = torch.arange(steps - 1, -1, -1) * stride  # e.g. 950, 900, ..., 0

    def start_index(self, t_star: int) -> int:
        """Index of the first sampling step at or below t* (conditioned sampling starts there)."""
        below = (self.timesteps <= t_star).nonzero()
        if len(below) == 0:
            raise ValueError(f"t* = {t_star} is below every sampling step")
        return int(below[0])

    def predict_x0(self, x_t: torch.Tensor, eps: torch.Tensor, t: int) -> torch.Tensor:
        """Eq. 14."""
        abar = self.abar[t].to(x_t)
        return (x_t - (1 - abar).sqrt() * eps) / abar.sqrt()

    def eps_from_x0(self, x_t: torch.Tensor, x0: torch.Tensor, t: int) -> torch.Tensor:
        """Eq. 19: the noise consistent with a (guided) x0 estimate."""
        abar = self.abar[t].to(x_t)
        return (x_t - abar.sqrt() * x0) / (1 - abar).sqrt()

    def step(self, x_t: torch.Tensor, eps: torch.Tensor, index: int, generator: torch.Generator | None = None,
             x0: torch.Tensor | None = None) -> torch.Tensor:
        """One DDIM step from timesteps[index] to the next, as T(R,O) Eq. 13 writes it:
        the deterministic direction uses the full DDIM sigma_t, and lambda
        (`noise_scale`) scales only the injected noise, so lambda = 0 is
        deterministic. x0 may be given (guidance, Eq. 18)."""
        t = int(self.timesteps[index])
        t_prev = int(self.timesteps[index + 1]) if index + 1 < len(self.timesteps) else -1
        abar_t = self.abar[t].to(x_t)
        abar_prev = self.abar[t_prev].to(x_t) if t_prev >= 0 else torch.ones((), dtype=x_t.dtype)
        x0 = self.predict_x0(x_t, eps, t) if x0 is None else x0
        sigma = ((1 - abar_prev) / (1 - abar_t)).sqrt() * (1 - abar_t / abar_prev).sqrt()
        direction = (1 - abar_prev - sigma.square()).clamp(min=0).sqrt() * eps
        if self.noise_scale == 0:
            return abar_prev.sqrt() * x0 + direction
        noise = torch.randn(x_t.shape, generator=generator, dtype=x_t.dtype).to(x_t.device)
        return abar_prev.sqrt() * x0 + direction + self.noise_scale * sigma * noise

    def noise_to(self, x0: torch.Tensor, t: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Eq. 16: x_{t*} from a given clean state (conditioned sampling)."""
        abar = self.abar[t].to(x0)
        noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype).to(x0.device)
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise
