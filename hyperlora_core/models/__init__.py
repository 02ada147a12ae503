"""Models (docs/design.md §4): ST-VAE, SALAD denoiser with drivable FiLM, style encoder f_θ, HyperLoRA f_ψ,
checkpoint I/O and the saved bundle. The text encoders live in :mod:`hyperlora_core.models.text`
(imported lazily: it pulls in transformers)."""
from .config import (
    DenoiserConfig,
    HyperLoRAConfig,
    ModelConfig,
    StyleEncoderConfig,
    TextEncoderConfig,
    VAEConfig,
)
from .denoiser import Denoiser
from .hyperlora import HyperLoRA
from .style_encoder import StyleEncoder
from .vae import STVAE, latent_mask_from_frames
from .checkpoint import (  # noqa: E402 (after the modules it builds)
    load_hyperlora_adapter,
    load_model,
    load_salad_checkpoint,
    save_model,
)
from .bundle import ModelBundle  # noqa: E402

__all__ = [
    "VAEConfig", "DenoiserConfig", "StyleEncoderConfig", "HyperLoRAConfig", "TextEncoderConfig", "ModelConfig",
    "STVAE", "Denoiser", "StyleEncoder", "HyperLoRA", "ModelBundle", "latent_mask_from_frames",
    "load_salad_checkpoint", "load_hyperlora_adapter", "save_model", "load_model",
]
