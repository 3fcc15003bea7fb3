"""Grasp generators: T(R,O) graph diffusion (and later DGTR), with their schedulers and IK.

Light to import (no torch): the CLI reads the default checkpoint path from here.
"""

from pathlib import Path

DEFAULT_CHECKPOINT = Path(__file__).parent / "checkpoints" / "tro_leap.safetensors"
