"""ModelConfig: the paper's sizes, a small CPU preset of the same structure, a strict JSON round trip."""
from __future__ import annotations

import json

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.models.config import (
    DenoiserConfig,
    DiffusionConfig,
    HyperLoRAConfig,
    ModelConfig,
    StyleEncoderConfig,
    TextEncoderConfig,
    VAEConfig,
)


def test_salad_preset_has_the_paper_sizes():
    cfg = ModelConfig.salad()
    assert cfg.vae.latent_dim == 32 and cfg.vae.contact_joints == (7, 10, 8, 11)
    d = cfg.denoiser
    assert (d.width, d.n_heads, d.ff_dim, d.n_layers, d.text_dim) == (256, 8, 1024, 5, 512)
    assert cfg.num_films == 20
    assert (cfg.style_encoder.latent_dim, cfg.style_encoder.hidden_dim, cfg.style_encoder.style_dim) == (32, 256, 256)
    h = cfg.hyperlora
    assert (h.style_dim, h.hidden_dim, h.rank, h.scale) == (256, 512, 2, 1.0)
    assert cfg.text_encoder.kind == "clip" and cfg.text_encoder.max_tokens == 77


def test_embedded_preset_keeps_the_structure():
    cfg = ModelConfig.embedded()
    assert cfg.num_films == 20 and cfg.denoiser.n_layers == 5
    assert cfg.hyperlora.rank == 2
    assert cfg.denoiser.width < ModelConfig.salad().denoiser.width and cfg.denoiser.n_heads == 4
    assert cfg.denoiser.text_dim == cfg.text_encoder.dim == 384
    assert cfg.denoiser.latent_dim == cfg.vae.latent_dim == cfg.style_encoder.latent_dim


def test_embedded_preset_has_the_documented_sizes():
    """The sizes the shipped weights were trained at (docs/design.md §7); a change here is a new bundle."""
    cfg = ModelConfig.embedded()
    assert cfg.vae.latent_dim == 16
    d = cfg.denoiser
    assert (d.latent_dim, d.width, d.n_heads, d.ff_dim, d.activation, d.text_dim) == (16, 48, 4, 144, "relu", 384)
    assert not d.temporal_rope
    s = cfg.style_encoder
    assert (s.latent_dim, s.hidden_dim, s.style_dim) == (16, 64, 64)
    assert (cfg.hyperlora.style_dim, cfg.hyperlora.hidden_dim) == (64, 128)
    t = cfg.text_encoder
    assert (t.kind, t.max_tokens, t.dim) == ("minilm", 32, 384)
    assert cfg.diffusion.zero_terminal_snr and cfg.diffusion.prediction_type == "v_prediction"


def test_json_is_indented_with_sorted_keys_so_config_files_diff_line_by_line():
    text = ModelConfig.embedded().to_json()
    lines = text.splitlines()
    assert lines[0] == "{" and lines[1] == '  "denoiser": {' and lines[2].startswith('    "activation": ')
    top = [line.strip().split('"')[1] for line in lines if line.startswith('  "')]
    assert top == sorted(top) == sorted(ModelConfig.embedded().to_dict())


def test_text_that_is_not_json_is_refused_with_the_parser_s_position():
    with pytest.raises(InputError) as err:
        ModelConfig.from_json('{\n  "vae": {,\n}')
    assert str(err.value) == ("ModelConfig: config is not valid JSON; expected a JSON object; "
                              "found Expecting property name enclosed in double quotes at line 2")
    assert err.value.__cause__ is None and err.value.__suppress_context__


@pytest.mark.parametrize("preset", ["salad", "embedded"])
def test_json_round_trip(preset):
    cfg = getattr(ModelConfig, preset)()
    text = cfg.to_json()
    json.loads(text)  # plain JSON
    assert ModelConfig.from_json(text) == cfg
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg


def test_unknown_keys_are_rejected_with_their_name():
    d = ModelConfig.embedded().to_dict()
    d["denoiser"]["widht"] = 64
    with pytest.raises(InputError, match="widht"):
        ModelConfig.from_dict(d)
    with pytest.raises(InputError, match="extra_section"):
        ModelConfig.from_dict({**ModelConfig.embedded().to_dict(), "extra_section": {}})


def test_inconsistent_widths_are_rejected():
    with pytest.raises(InputError, match="denoiser.latent_dim"):
        ModelConfig(vae=VAEConfig(latent_dim=16))
    with pytest.raises(InputError, match="hyperlora.style_dim"):
        ModelConfig(hyperlora=HyperLoRAConfig(style_dim=64))
    with pytest.raises(InputError, match="text_encoder.dim"):
        ModelConfig(text_encoder=TextEncoderConfig(dim=384))


@pytest.mark.parametrize("make", [
    lambda: DenoiserConfig(n_layers=4),          # the skip transformer needs an odd count
    lambda: DenoiserConfig(width=250, n_heads=8),  # heads must divide the width
    lambda: VAEConfig(kernel_size=4),
    lambda: VAEConfig(contact_joints=(7, 8, 10, 11)),
    lambda: StyleEncoderConfig(num_layers=0),
    lambda: HyperLoRAConfig(rank=0),
])
def test_invalid_values_are_rejected(make):
    with pytest.raises(InputError):
        make()


def test_prediction_type_is_written_only_when_it_is_not_salads():
    """Configs written before the field existed (every SALAD import, bundles up to 2c3fa779) must keep their
    JSON and so their content hash; an x0 ("sample") denoiser must say so and read back the same."""
    plain = ModelConfig.embedded()
    assert "prediction_type" not in plain.to_dict()["diffusion"]
    assert ModelConfig.from_dict(plain.to_dict()) == plain
    x0 = plain.replace(diffusion=plain.diffusion.replace(prediction_type="sample"))
    assert x0.to_dict()["diffusion"]["prediction_type"] == "sample"
    assert ModelConfig.from_dict(x0.to_dict()) == x0
    with pytest.raises(InputError, match="prediction_type.*'v_prediction' or 'sample'.*'eps'"):
        DiffusionConfig(prediction_type="eps")
