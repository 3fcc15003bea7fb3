"""Grasp models' weights on disk, safetensors with JSON metadata. A T(R,O) model for a set of hands: the
denoiser, and the frozen patch VQ-VAE when the model uses one, so the file is complete on its own, with the
model config, hands and dataset version. A DGTR model for one hand (metadata `model: dgtr`, written by
planner/grasp_models/dgtr_train.py): its weights, preset and hand. Training writes them, inference reads them."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from planner.grasp_models.dgtr import DGTR, DGTRConfig
from planner.grasp_models.patch_vqvae import PatchVQVAE, PatchVQVAEConfig
from planner.grasp_models.tro_denoiser import DenoiserConfig
from planner.grasp_models.tro_graph import HandGraphSpec
from planner.grasp_models.tro_model import TROConfig, TROGraspModel


def build_model(preset: str, hands: list[str], patch_vqvae: PatchVQVAE | None = None
                ) -> tuple[TROGraspModel, dict[str, HandModel]]:
    config = TROConfig(denoiser=DenoiserConfig.preset(preset))
    models = {h: HandModel(load_assembly(h)) for h in hands}
    specs = {h: HandGraphSpec.from_hand_model(h, m, config.max_links) for h, m in models.items()}
    palms = {h: m.link_names.index(m.kinematics.assembly.palm_link) for h, m in models.items()}
    return TROGraspModel(config, specs, palms, patch_vqvae), models


VQVAE_PREFIX = "patch_vqvae."
"""Key prefix of the frozen patch VQ-VAE's weights inside a grasp checkpoint that uses one: the
checkpoint is then complete on its own."""


def save_checkpoint(network: torch.nn.Module, path: Path, metadata: dict, patch_vqvae: PatchVQVAE | None = None) -> Path:
    """`network`'s weights (T(R,O)'s denoiser, or a DGTR model) with `metadata` as JSON, written whole then
    renamed: a crash never leaves half a checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = dict(network.state_dict())
    if patch_vqvae is not None:
        tensors.update({VQVAE_PREFIX + k: v for k, v in patch_vqvae.state_dict().items()})
        metadata = {**metadata, "patch_vqvae": asdict(patch_vqvae.config)}
    meta = {k: json.dumps(v) for k, v in metadata.items()}
    tmp = path.with_suffix(".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def denoiser_tensors(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The denoiser's weights of a checkpoint's tensors (the patch VQ-VAE's left out)."""
    return {k: v for k, v in tensors.items() if not k.startswith(VQVAE_PREFIX)}


def checkpoint_metadata(path: Path) -> dict:
    from safetensors import SafetensorError, safe_open

    if not Path(path).is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: json.loads(v) for k, v in (f.metadata() or {}).items()}
    except (OSError, ValueError, SafetensorError) as exc:
        raise ValueError(f"{path}: not a readable safetensors checkpoint ({exc})") from exc


def checkpoint_model(path: Path) -> str:
    """"dgtr" or "tro": which grasp model a checkpoint holds."""
    return "dgtr" if checkpoint_metadata(path).get("model") == "dgtr" else "tro"


def load_dgtr_checkpoint(path: Path) -> tuple[DGTR, dict[str, HandModel], dict]:
    """A DGTR model (eval mode), {its hand: the hand's model}, the checkpoint's metadata."""
    meta = checkpoint_metadata(path)
    if meta.get("model") != "dgtr" or "preset" not in meta or "hand" not in meta:
        raise ValueError(f"{path}: not a DGTR checkpoint (metadata lacks model: dgtr, preset, hand)")
    hand = HandModel(load_assembly(meta["hand"]))
    model = DGTR(DGTRConfig.from_metadata(meta["preset"], meta.get("dgtr")), hand.kinematics.lower.float(),
                 hand.kinematics.upper.float())
    model.load_state_dict(load_file(str(path)))
    model.eval()
    return model, {meta["hand"]: hand}, meta


def load_checkpoint(path: Path) -> tuple[TROGraspModel, dict[str, HandModel], dict]:
    meta = checkpoint_metadata(path)
    if "preset" not in meta or "hands" not in meta:
        raise ValueError(f"{path}: not a T(R,O) checkpoint (metadata lacks preset/hands)")
    tensors = load_file(str(path))
    vqvae = None
    if "patch_vqvae" in meta:
        vqvae = PatchVQVAE(PatchVQVAEConfig.from_dict(meta["patch_vqvae"]))
        vqvae.load_state_dict({k[len(VQVAE_PREFIX):]: v for k, v in tensors.items() if k.startswith(VQVAE_PREFIX)})
    model, hands = build_model(meta["preset"], meta["hands"], vqvae)
    model.denoiser.load_state_dict(denoiser_tensors(tensors))
    model.eval()
    return model, hands, meta
