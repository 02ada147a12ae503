"""Every refusal of the model configs, as the user reads it (source, field, what was expected, what was found): the
VAE's fixed layout, the denoiser's shapes and options, HyperLoRA's scale and rank, the noise schedule, parts of a
ModelConfig that disagree, and the text encoder's settings. The expected texts are written out, not rebuilt."""
from __future__ import annotations

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.models.config import (DenoiserConfig, DiffusionConfig, HyperLoRAConfig, ModelConfig,
                                          StyleEncoderConfig, VAEConfig)
from hyperlora_core.models.text_config import TextEncoderConfig

CASES = [
    (lambda: VAEConfig(feature_dim=262),
     'VAEConfig: invalid model config value; field feature_dim; expected 263 (HumanML3D); found 262'),
    (lambda: VAEConfig(n_layers=3),
     'VAEConfig: invalid model config value; field n_layers; expected 2 (pooling 22->12->7); found 3'),
    (lambda: VAEConfig(n_extra_layers=-1),
     'VAEConfig: invalid model config value; field n_extra_layers; expected an int >= 0; found -1'),
    (lambda: VAEConfig(kernel_size=4),
     'VAEConfig: invalid model config value; field kernel_size; expected an odd int; found 4'),
    (lambda: VAEConfig(activation='tanh'),
     "VAEConfig: invalid model config value; field activation; expected one of ('gelu', 'relu', 'silu'); found 'tanh'"),
    (lambda: VAEConfig(norm='batch'),
     "VAEConfig: invalid model config value; field norm; expected 'none' or 'layer'; found 'batch'"),
    (lambda: VAEConfig(dropout=1.0),
     'VAEConfig: invalid model config value; field dropout; expected in [0, 1); found 1.0'),
    (lambda: VAEConfig(contact_joints=(7, 8, 10, 11)),
     "VAEConfig: invalid model config value; field contact_joints; expected (7, 10, 8, 11), the order of the 263-d layout's contact bits; found (7, 8, 10, 11)"),
    (lambda: VAEConfig(latent_dim=0),
     'VAEConfig: invalid config value; field latent_dim; expected a positive int; found 0'),
    (lambda: DenoiserConfig(temporal_rope=1),
     'DenoiserConfig: invalid model config value; field temporal_rope; expected a bool; found 1'),
    (lambda: DenoiserConfig(n_layers=4),
     'DenoiserConfig: invalid model config value; field n_layers; expected an odd int (skip transformer); found 4'),
    (lambda: DenoiserConfig(width=256, n_heads=7),
     'DenoiserConfig: invalid model config value; field n_heads; expected a divisor of width 256; found 7'),
    (lambda: DenoiserConfig(width=255, n_heads=5, temporal_rope=False),
     'DenoiserConfig: invalid model config value; field width; expected an even int (sinusoidal embeddings); found 255'),
    (lambda: DenoiserConfig(activation='silu'),
     "DenoiserConfig: invalid model config value; field activation; expected 'gelu' or 'relu'; found 'silu'"),
    (lambda: DenoiserConfig(dropout=-0.1),
     'DenoiserConfig: invalid model config value; field dropout; expected in [0, 1); found -0.1'),
    (lambda: HyperLoRAConfig(scale=True),
     'HyperLoRAConfig: invalid model config value; field scale; expected a number; found True'),
    (lambda: HyperLoRAConfig(rank=0),
     'HyperLoRAConfig: invalid config value; field rank; expected a positive int; found 0'),
    (lambda: DiffusionConfig(prediction_type='epsilon'),
     "DiffusionConfig: invalid model config value; field prediction_type; expected 'v_prediction' or 'sample'; found 'epsilon'"),
    (lambda: DiffusionConfig(beta_start=0.02, beta_end=0.01),
     'DiffusionConfig: invalid model config value; field beta_start/beta_end; expected 0 < beta_start <= beta_end < 1; found (0.02, 0.01)'),
    (lambda: DiffusionConfig(zero_terminal_snr=1),
     'DiffusionConfig: invalid model config value; field zero_terminal_snr; expected a bool; found 1'),
    (lambda: ModelConfig(vae=VAEConfig(latent_dim=16), denoiser=DenoiserConfig(latent_dim=16), style_encoder=StyleEncoderConfig(latent_dim=8)),
     'ModelConfig: invalid model config value; field style_encoder.latent_dim; expected the VAE latent width 16; found 8'),
    (lambda: ModelConfig(hyperlora=HyperLoRAConfig(style_dim=128)),
     "ModelConfig: invalid model config value; field hyperlora.style_dim; expected the style encoder's style_dim 256; found 128"),
    (lambda: ModelConfig(text_encoder=TextEncoderConfig(dim=384)),
     "ModelConfig: invalid model config value; field text_encoder.dim; expected None or the denoiser's text_dim 512; found 384"),
    (lambda: TextEncoderConfig(kind='bert'),
     "TextEncoderConfig: invalid text encoder config value; field kind; expected 'minilm' or 'clip'; found 'bert'"),
    (lambda: TextEncoderConfig(max_tokens=1),
     'TextEncoderConfig: invalid text encoder config value; field max_tokens; expected an int >= 2; found 1'),
    (lambda: TextEncoderConfig(path=3),
     'TextEncoderConfig: invalid text encoder config value; field path; expected None or a str; found 3'),
    (lambda: TextEncoderConfig(cache_dir=b'x'),
     "TextEncoderConfig: invalid text encoder config value; field cache_dir; expected None or a str; found b'x'"),
    (lambda: TextEncoderConfig(dim=0),
     'TextEncoderConfig: invalid text encoder config value; field dim; expected None or a positive int; found 0'),
    (lambda: DenoiserConfig(width=60, n_heads=4, temporal_rope=True),
     'DenoiserConfig: invalid model config value; field temporal_rope; expected an even head width (width / n_heads = 15); found True'),
]


@pytest.mark.parametrize("build, message", CASES, ids=[m.split(";")[0].split(":")[0] + "." + m.split("; field ")[1]
                                                         .split(";")[0] for _, m in CASES])
def test_each_invalid_config_value_is_refused_with_its_full_message(build, message):
    with pytest.raises(InputError) as err:
        build()
    assert str(err.value) == message
