"""Small differentiable computations recorded once per input shape as one graph of plain operations and
run without Python or the autograd engine in between. At the batch sizes grasp generation runs (1-16
grasps) a gradient step is bound by per-op overhead - of autograd's backward nodes as much as of the
forward - not by arithmetic. `make_fx` runs the function, autograd's backward included, under a tracer
(about a second for AB-TTA's loss); `torch.jit.trace` then runs the recorded operations as one graph.
The values are the same (to the bit where measured). What the function reads besides its inputs (weights, configs) is
frozen into the graph: record only functions of their inputs."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch
from torch.fx.experimental.proxy_tensor import make_fx


def record(function: Callable[..., torch.Tensor], inputs: tuple[torch.Tensor, ...]) -> torch.jit.ScriptModule:
    """`function`'s operations on inputs of these shapes and dtypes, as one graph."""
    graph = make_fx(function)(*inputs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.trace: see planner.grasp_models.sampling
        return torch.jit.trace(graph, inputs, check_trace=False)


def shape_key(inputs: tuple[torch.Tensor, ...]) -> tuple:
    return tuple((tuple(t.shape), t.dtype) for t in inputs)
