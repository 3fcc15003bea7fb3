"""Grasp generators: T(R,O) graph diffusion and DGTR set prediction, with their schedulers, IK and
refinement.

Light to import (no torch): the CLI and the graph nodes read the shipped checkpoints' paths from here.
"""

from pathlib import Path

DEFAULT_CHECKPOINT = Path(__file__).parent / "checkpoints" / "tro_leap.safetensors"
"""The default grasp model: T(R,O) for the LEAP hand."""

SHIPPED_CHECKPOINTS = {"tro": DEFAULT_CHECKPOINT,
                       "dgtr": Path(__file__).parent / "checkpoints" / "dgtr_leap.safetensors"}
"""The shipped checkpoint of each grasp model, by the name `--model` / the grasp node's `model:` take."""


def model_checkpoint(model: str, checkpoint: str | Path | None = None) -> Path:
    """The checkpoint to load for `model` ("tro" or "dgtr"): `checkpoint` if given, else the shipped one."""
    if model not in SHIPPED_CHECKPOINTS:
        raise ValueError(f"unknown grasp model {model!r}: choose one of {sorted(SHIPPED_CHECKPOINTS)}")
    return Path(checkpoint) if checkpoint else SHIPPED_CHECKPOINTS[model]
