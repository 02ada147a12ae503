"""Model sizes: frozen dataclasses, the one source of defaults (docs/design.md §4, docs/model_interfaces.md).

``ModelConfig.salad()`` carries the sizes of the public SALAD backbone and HyperLoRA adapter, so a real
``net_best_fid.tar`` and adapter state dict load into modules built from it. ``ModelConfig.embedded()``
keeps the same structure (5-layer skip transformer, so F = 20 FiLM generators; 22 -> 12 -> 7 joint
pooling; rank-2 HyperLoRA) at widths a 2-core CPU can train and sample with.

Every config has ``to_dict`` / ``from_dict``; ``ModelConfig`` adds ``to_json`` / ``from_json``. Unknown
keys, wrong types and inconsistent sizes raise :class:`~hyperlora_core.errors.InputError` naming the
field, because these dicts come from files users edit.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from hyperlora_core.errors import InputError
from hyperlora_core.typed_config import TypedConfig
from hyperlora_core.typed_config import positive_ints as _positive_int
# The text encoder's config lives with its protocol (models/text_config.py, no encoder imported);
# re-exported here so ``config.py`` stays the one place to import every model config from.
from hyperlora_core.models.text_config import TextEncoderConfig

__all__ = [
    "VAEConfig", "DenoiserConfig", "StyleEncoderConfig", "HyperLoRAConfig", "TextEncoderConfig",
    "DiffusionConfig", "ModelConfig", "FILMS_PER_LAYER", "PREDICTION_TYPES",
]

FILMS_PER_LAYER = 4  # temporal, skeletal, cross-attention and FFN FiLM generators of one layer
PREDICTION_TYPES = ("v_prediction", "sample")  # what a denoiser may output (DiffusionConfig.prediction_type)
_ACTIVATIONS = ("gelu", "relu", "silu")


def _check(cond: bool, source: str, field_name: str, expected: str, found: Any) -> None:
    if not cond:
        raise InputError(source, "invalid model config value", field=field_name, expected=expected,
                         found=repr(found))


@dataclass(frozen=True)
class VAEConfig(TypedConfig):
    """ST-VAE (docs/design.md §4): per-joint MLPs to ``latent_dim``, two skeleto-temporal levels 22->12->7.

    Reference values (SALAD ``t2m_vae_gelu``): latent 32, one extra ResSTConv per level, kernel 3, GELU,
    no norm, dropout 0.1, contact bits on joints 7, 10, 8, 11. ``n_layers`` is fixed at 2 by the pooling
    tables and kept only so a config says what it builds.
    """

    feature_dim: int = 263
    latent_dim: int = 32
    n_layers: int = 2
    n_extra_layers: int = 1
    kernel_size: int = 3
    activation: str = "gelu"
    norm: str = "none"
    dropout: float = 0.1
    contact_joints: tuple[int, ...] = (7, 10, 8, 11)

    def __post_init__(self) -> None:
        _positive_int(self, "latent_dim", "kernel_size")
        _check(self.feature_dim == 263, "VAEConfig", "feature_dim", "263 (HumanML3D)", self.feature_dim)
        _check(self.n_layers == 2, "VAEConfig", "n_layers", "2 (pooling 22->12->7)", self.n_layers)
        _check(isinstance(self.n_extra_layers, int) and self.n_extra_layers >= 0, "VAEConfig",
               "n_extra_layers", "an int >= 0", self.n_extra_layers)
        _check(self.kernel_size % 2 == 1, "VAEConfig", "kernel_size", "an odd int", self.kernel_size)
        _check(self.activation in _ACTIVATIONS, "VAEConfig", "activation", f"one of {_ACTIVATIONS}",
               self.activation)
        _check(self.norm in ("none", "layer"), "VAEConfig", "norm", "'none' or 'layer'", self.norm)
        _check(0.0 <= self.dropout < 1.0, "VAEConfig", "dropout", "in [0, 1)", self.dropout)
        _check(tuple(self.contact_joints) == (7, 10, 8, 11), "VAEConfig", "contact_joints",
               "(7, 10, 8, 11), the order of the 263-d layout's contact bits", self.contact_joints)


@dataclass(frozen=True)
class DenoiserConfig(TypedConfig):
    """Skip-transformer denoiser (docs/design.md §4): ``n_layers`` (odd) STTransformer layers of ``width``,
    ``4 * n_layers`` FiLM generators. ``latent_dim`` is the VAE latent width D, ``num_joints`` the 7
    pooled latent joints, ``text_dim`` the text-feature width E (512 CLIP ViT-B/32, 384 MiniLM)."""

    latent_dim: int = 32
    num_joints: int = 7
    width: int = 256
    n_heads: int = 8
    ff_dim: int = 1024
    n_layers: int = 5
    dropout: float = 0.1
    activation: str = "gelu"
    text_dim: int = 512
    # Rotary position embedding (Su et al. 2021) on the temporal attention's queries and keys, so attention scores
    # depend on the frame offset: not SALAD's (its only positions are the input sinusoid), parameter-free, so a
    # real checkpoint's keys are the same either way. Off for SALAD; see docs/fidelity.md, "The cause".
    temporal_rope: bool = False
    WRITTEN_WHEN_SET = ("temporal_rope",)

    def __post_init__(self) -> None:
        _positive_int(self, "latent_dim", "num_joints", "width", "n_heads", "ff_dim", "n_layers", "text_dim")
        _check(isinstance(self.temporal_rope, bool), "DenoiserConfig", "temporal_rope", "a bool", self.temporal_rope)
        _check(not self.temporal_rope or (self.width // self.n_heads) % 2 == 0, "DenoiserConfig", "temporal_rope",
               f"an even head width (width / n_heads = {self.width / self.n_heads:g})", self.temporal_rope)
        _check(self.n_layers % 2 == 1, "DenoiserConfig", "n_layers", "an odd int (skip transformer)",
               self.n_layers)
        _check(self.width % self.n_heads == 0, "DenoiserConfig", "n_heads", f"a divisor of width {self.width}",
               self.n_heads)
        _check(self.width % 2 == 0, "DenoiserConfig", "width", "an even int (sinusoidal embeddings)", self.width)
        _check(self.activation in ("gelu", "relu"), "DenoiserConfig", "activation", "'gelu' or 'relu'",
               self.activation)
        _check(0.0 <= self.dropout < 1.0, "DenoiserConfig", "dropout", "in [0, 1)", self.dropout)

    @property
    def num_films(self) -> int:
        return FILMS_PER_LAYER * self.n_layers


@dataclass(frozen=True)
class StyleEncoderConfig(TypedConfig):
    """Style encoder f_θ: a per-token MLP of ``num_layers`` Linears latent_dim -> hidden ... -> style_dim
    (ReLU between), masked mean, L2 norm. SALAD/HyperLoRA: 32 -> 256 -> 256 -> 256 -> 256."""

    latent_dim: int = 32
    hidden_dim: int = 256
    style_dim: int = 256
    num_layers: int = 4

    def __post_init__(self) -> None:
        _positive_int(self, "latent_dim", "hidden_dim", "style_dim", "num_layers")


@dataclass(frozen=True)
class HyperLoRAConfig(TypedConfig):
    """HyperLoRA f_ψ: per FiLM generator, s -> project (style_dim -> hidden_dim -> style_dim) -> heads
    giving A(s) ∈ R^{rank×W}, B(s) ∈ R^{2W×rank}; ΔW = scale · B A. SALAD: 256, 512, rank 2, scale 1."""

    style_dim: int = 256
    hidden_dim: int = 512
    rank: int = 2
    scale: float = 1.0

    def __post_init__(self) -> None:
        _positive_int(self, "style_dim", "hidden_dim", "rank")
        _check(isinstance(self.scale, (int, float)) and not isinstance(self.scale, bool), "HyperLoRAConfig",
               "scale", "a number", self.scale)


@dataclass(frozen=True)
class DiffusionConfig(TypedConfig):
    """The noise schedule the denoiser was trained on (docs/design.md §4 "Diffusion").

    SALAD's (the defaults): 1000 steps, scaled-linear betas 0.00085 -> 0.012. ``zero_terminal_snr``
    rescales them so ᾱ at the last train step is exactly 0 (Lin et al. 2024, "Common Diffusion Noise
    Schedules and Sample Steps are Flawed", Alg. 1). The embedded bundle is trained with it: under
    SALAD's schedule ᾱ_999 = 0.0047 and a posture offset that is constant over every latent token stays
    readable from z_T, so the backbone copies posture from the noise and the adapter never learns it
    (docs/fidelity.md). A real SALAD checkpoint keeps SALAD's schedule.
    """

    num_train_steps: int = 1000
    beta_start: float = 0.00085
    beta_end: float = 0.012
    zero_terminal_snr: bool = False
    # What the denoiser outputs: SALAD's v ("v_prediction") or x0 itself ("sample"). Under v-prediction the small
    # embedded denoiser leaves part of its input noise in x̂0; predicting x0 halves that (docs/fidelity.md, "Where
    # the gait is lost"). Every shipped bundle so far predicts v.
    prediction_type: str = "v_prediction"
    WRITTEN_WHEN_SET = ("prediction_type",)

    def __post_init__(self) -> None:
        _positive_int(self, "num_train_steps")
        _check(self.prediction_type in PREDICTION_TYPES, "DiffusionConfig", "prediction_type",
               " or ".join(map(repr, PREDICTION_TYPES)), self.prediction_type)
        _check(0.0 < self.beta_start <= self.beta_end < 1.0, "DiffusionConfig", "beta_start/beta_end",
               "0 < beta_start <= beta_end < 1", (self.beta_start, self.beta_end))
        _check(isinstance(self.zero_terminal_snr, bool), "DiffusionConfig", "zero_terminal_snr", "a bool",
               self.zero_terminal_snr)


@dataclass(frozen=True)
class ModelConfig(TypedConfig):
    """All five model configs, checked against each other (the widths that must agree do)."""

    vae: VAEConfig = field(default_factory=VAEConfig)
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    style_encoder: StyleEncoderConfig = field(default_factory=StyleEncoderConfig)
    hyperlora: HyperLoRAConfig = field(default_factory=HyperLoRAConfig)
    text_encoder: TextEncoderConfig = field(default_factory=TextEncoderConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)

    def __post_init__(self) -> None:
        d = self.vae.latent_dim
        _check(self.denoiser.latent_dim == d, "ModelConfig", "denoiser.latent_dim",
               f"the VAE latent width {d}", self.denoiser.latent_dim)
        _check(self.style_encoder.latent_dim == d, "ModelConfig", "style_encoder.latent_dim",
               f"the VAE latent width {d}", self.style_encoder.latent_dim)
        _check(self.hyperlora.style_dim == self.style_encoder.style_dim, "ModelConfig", "hyperlora.style_dim",
               f"the style encoder's style_dim {self.style_encoder.style_dim}", self.hyperlora.style_dim)
        tdim = self.text_encoder.dim
        _check(tdim is None or tdim == self.denoiser.text_dim, "ModelConfig", "text_encoder.dim",
               f"None or the denoiser's text_dim {self.denoiser.text_dim}", tdim)

    @property
    def num_films(self) -> int:
        return self.denoiser.num_films

    @classmethod
    def salad(cls, clip_path: str | None = None) -> "ModelConfig":
        """The paper's sizes: SALAD VAE (D 32) and denoiser (W 256, 8 heads, ff 1024, 5 layers, CLIP
        ViT-B/32 text, 77 tokens), style MLP 32->256x4, HyperLoRA 256->512->256, rank 2."""
        return cls(
            vae=VAEConfig(),
            denoiser=DenoiserConfig(),
            style_encoder=StyleEncoderConfig(),
            hyperlora=HyperLoRAConfig(),
            text_encoder=TextEncoderConfig(kind="clip", path=clip_path, max_tokens=77, dim=512),
        )

    @classmethod
    def embedded(cls) -> "ModelConfig":
        """Small sizes for the CPU-trained default weights: the structure of :meth:`salad` (5 layers so
        F = 20, 22->12->7 pooling, rank-2 HyperLoRA) at D 16, W 48, 4 heads, ff 144 (ReLU), style dim 64,
        MiniLM text (384-d, 32 tokens). Why these widths: docs/design.md §7 "Embedded corpus and sizes".
        """
        d = 16
        return cls(
            vae=VAEConfig(latent_dim=d),
            denoiser=DenoiserConfig(latent_dim=d, width=48, n_heads=4, ff_dim=144, activation="relu",
                                    text_dim=384),
            style_encoder=StyleEncoderConfig(latent_dim=d, hidden_dim=64, style_dim=64),
            hyperlora=HyperLoRAConfig(style_dim=64, hidden_dim=128),
            text_encoder=TextEncoderConfig(kind="minilm", max_tokens=32, dim=384),
            diffusion=DiffusionConfig(zero_terminal_snr=True),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise InputError("ModelConfig", "config is not valid JSON", expected="a JSON object",
                             found=f"{e.msg} at line {e.lineno}") from None
        return cls.from_dict(d)
