"""Grasp generators: T(R,O) graph diffusion and DGTR set prediction, with their schedulers, IK and
refinement.

Light to import (no torch): the CLI and the graph nodes read the shipped checkpoints' paths from here.
"""

from pathlib import Path

CHECKPOINTS = Path(__file__).parent / "checkpoints"

DEFAULT_CHECKPOINT = CHECKPOINTS / "tro_leap.safetensors"
"""The default grasp model: T(R,O) for the LEAP hand."""

SHIPPED_CHECKPOINTS = {"tro": {"leap": DEFAULT_CHECKPOINT, "allegro": CHECKPOINTS / "tro_allegro.safetensors"},
                       "dgtr": {"leap": CHECKPOINTS / "dgtr_leap.safetensors"}}
"""The shipped checkpoint of each grasp model (by the name `--model` / the grasp node's `model:` take) for
each hand it has been trained for; each has a model card beside it."""


def model_checkpoint(model: str, checkpoint: str | Path | None = None, hand: str = "leap") -> Path:
    """The checkpoint to load for `model` ("tro" or "dgtr") and `hand`: `checkpoint` if given, else the
    shipped one."""
    if model not in SHIPPED_CHECKPOINTS:
        raise ValueError(f"unknown grasp model {model!r}: choose one of {sorted(SHIPPED_CHECKPOINTS)}")
    if checkpoint:
        return Path(checkpoint)
    shipped = SHIPPED_CHECKPOINTS[model]
    if hand not in shipped:
        raise ValueError(f"no shipped {model} model for the {hand!r} hand (shipped for {sorted(shipped)}): "
                         f"train one (deploy train) and pass its checkpoint")
    return shipped[hand]
