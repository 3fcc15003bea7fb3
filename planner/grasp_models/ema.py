"""An exponential moving average of a network's weights, kept beside the network (not inside it) so the
trainer decides when it is updated, validated and written.

Why: a diffusion model's samples are sensitive to the last optimiser steps (millimetres of penetration
here); the averaged weights sample better and change little between checkpoints, where the raw weights
of one epoch and the next gave 41 % and 6 % validation success (the VQ-token run, epochs 40 and 50).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


class WeightAverage:
    def __init__(self, network: torch.nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.updates = 0
        self.average = {k: v.detach().clone() for k, v in network.state_dict().items()}

    def _rate(self) -> float:
        # Early on the average would be dominated by the initial weights; the warm-up lets it follow the
        # network until about 1 / (1 - decay) updates have been made.
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, network: torch.nn.Module) -> None:
        rate = self._rate()
        for name, value in network.state_dict().items():
            kept = self.average[name]
            if kept.is_floating_point():
                kept.lerp_(value.detach(), 1.0 - rate)
            else:
                kept.copy_(value)
        self.updates += 1

    @contextlib.contextmanager
    def applied(self, network: torch.nn.Module) -> Iterator[None]:
        """The network carries the averaged weights inside the block, its own weights again after it."""
        own = {k: v.detach().clone() for k, v in network.state_dict().items()}
        network.load_state_dict(self.average)
        try:
            yield
        finally:
            network.load_state_dict(own)

    def state_dict(self) -> dict:
        return {"average": self.average, "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        missing = set(self.average) ^ set(state["average"])
        if missing:
            raise ValueError(f"weight average does not match the network: {sorted(missing)[:3]}")
        self.average = {k: v.detach().clone() for k, v in state["average"].items()}
        self.updates = int(state["updates"])
