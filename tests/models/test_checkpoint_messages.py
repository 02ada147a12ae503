"""Reference checkpoints and module files: every message names the file it is about, and the defaults are the ones
documented (a VAE by default, SALAD's sizes unless a config is given, seed 0)."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.checkpoint import (load_hyperlora_adapter, load_salad_checkpoint, read_torch_checkpoint,
                                              reference_adapter_state_dict, salad_state_dict, save_model)
from hyperlora_core.models.config import ModelConfig, StyleEncoderConfig, TextEncoderConfig, VAEConfig
from hyperlora_core.models.hyperlora import HyperLoRA
from hyperlora_core.models.style_encoder import StyleEncoder
from hyperlora_core.models.vae import STVAE


def test_an_unreadable_checkpoint_quotes_the_reader_s_first_line_exactly(tmp_path):
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"not a zip at all\nsecond line")
    try:
        torch.load(bad, map_location="cpu", weights_only=True)
    except Exception as e:  # what torch says, to compare the message with
        first = str(e).strip().splitlines()[0]
        kind = type(e).__name__
    with pytest.raises(InputError) as err:
        read_torch_checkpoint(bad)
    assert first and str(err.value).endswith(f"; found {kind}: {first[:300]}")


@pytest.mark.parametrize("obj, field", [({"vae": 5}, "vae"), ({"vae": {"w": 3}}, "w")])
def test_a_bad_part_is_refused_naming_the_checkpoint_and_the_part(tmp_path, obj, field):
    path = tmp_path / "ck.tar"
    torch.save(obj, path)
    with pytest.raises(InputError) as err:
        salad_state_dict(path, "vae")
    assert str(err.value).startswith(f"{path}: ") and f"; field {field}; " in str(err.value)


def test_a_bare_state_dict_that_does_not_fit_is_refused_naming_the_checkpoint(tmp_path):
    path = tmp_path / "bare.tar"
    torch.save({"w": torch.ones(2)}, path)
    assert set(salad_state_dict(path, "vae")) == {"w"}
    with pytest.raises(InputError) as err:
        load_salad_checkpoint(path)  # the part defaults to the VAE
    assert str(err.value).startswith(f"{path}: checkpoint does not match the STVAE: ")


def test_a_salad_vae_checkpoint_loads_with_the_given_sizes_or_salad_s(tmp_path):
    small = VAEConfig(latent_dim=8)
    torch.manual_seed(0)
    vae = STVAE(small)
    path = tmp_path / "vae.tar"
    torch.save({"vae": vae.state_dict()}, path)
    back = load_salad_checkpoint(path, cfg=small)
    assert back.cfg == small and all(torch.equal(a, b) for a, b in zip(back.state_dict().values(),
                                                                         vae.state_dict().values()))
    with pytest.raises(InputError, match="checkpoint does not match the STVAE"):
        load_salad_checkpoint(path)  # SALAD's latent width is not 8
    torch.save({"vae": STVAE(ModelConfig.salad().vae).state_dict()}, path)
    assert load_salad_checkpoint(path).cfg == ModelConfig.salad().vae


def _adapter(cfg):
    torch.manual_seed(0)
    style = StyleEncoder(cfg.style_encoder)
    hyper = HyperLoRA(cfg.hyperlora, cfg.denoiser.num_films, cfg.denoiser.width)
    return reference_adapter_state_dict(style, hyper, cfg.denoiser.n_layers)


def test_an_adapter_file_that_does_not_fit_is_refused_naming_the_file_and_what_it_should_be(tmp_path,
                                                                                          reference_config):
    state = _adapter(reference_config)
    path = tmp_path / "adapter.pt"
    torch.save({k: v for k, v in state.items() if k != next(iter(state))}, path)
    with pytest.raises(InputError) as err:
        load_hyperlora_adapter(path, reference_config)
    assert str(err.value).startswith(f"{path}: checkpoint does not match the HyperLoRA adapter: 1 missing key(s): ")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(InputError) as err:
        load_hyperlora_adapter(tmp_path / "list.pt", reference_config)
    assert str(err.value) == f"{tmp_path / 'list.pt'}: not a state dict; expected a mapping of name -> tensor; found list"
    torch.save(state, path)
    style, hyper = load_hyperlora_adapter(path, reference_config)
    assert torch.equal(reference_adapter_state_dict(style, hyper, reference_config.denoiser.n_layers)[next(iter(state))],
                       next(iter(state.values())))


def test_an_adapter_key_of_no_known_part_is_named_in_the_message(tmp_path, reference_config):
    from hyperlora_core.models.checkpoint import adapter_state_dicts

    state = dict(_adapter(reference_config))
    state["denoiser.transformer.9.temp_film.lora.x"] = torch.ones(1)
    state["other.w"] = torch.ones(1)
    with pytest.raises(InputError) as err:
        adapter_state_dicts(state, reference_config.denoiser.n_layers, "adapter.pt")
    assert str(err.value) == ("adapter.pt: 2 adapter key(s) belong to no style encoder or FiLM generator: "
                              "denoiser.transformer.9.temp_film.lora.x, other.w; field denoiser.transformer.9.temp_film.lora.x; "
                              "expected style_encoder.* or denoiser.transformer.<layer>.<temp|skel|cross|ffn>_film.lora.*; "
                              "found denoiser.transformer.9.temp_film.lora.x")


def test_save_model_refuses_other_modules_and_a_config_the_module_was_not_built_with(tmp_path):
    with pytest.raises(TypeError) as err:
        save_model(nn.Linear(2, 2), None, tmp_path, "x")
    assert str(err.value) == "save_model: unsupported module type Linear"
    cfg = StyleEncoderConfig(latent_dim=16, hidden_dim=8, style_dim=8, num_layers=2)
    with pytest.raises(ValueError) as err:
        save_model(StyleEncoder(cfg), StyleEncoderConfig(latent_dim=16, hidden_dim=8, style_dim=8, num_layers=3),
                   tmp_path, "enc")
    assert str(err.value) == "save_model('enc'): cfg differs from the config the module was built with"
    assert not (tmp_path / "enc.json").exists()


def test_salad_s_preset_names_its_clip_encoder_in_full():
    cfg = ModelConfig.salad(clip_path="/models/clip")
    assert cfg.text_encoder == TextEncoderConfig(kind="clip", path="/models/clip", max_tokens=77, dim=512)
    assert cfg.text_encoder.dim == 512 and cfg.text_encoder.path == "/models/clip"


def test_a_bundle_is_created_from_seed_0_by_default():
    a, b = ModelBundle.create(ModelConfig.embedded()), ModelBundle.create(ModelConfig.embedded(), seed=0)
    assert a.content_hash() == b.content_hash() != ModelBundle.create(ModelConfig.embedded(), seed=1).content_hash()
