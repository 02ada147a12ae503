"""Refusals of the model layer as the user reads them: a state dict that does not fit (every category listed, eight
keys each, then a count), normalisation vectors of the wrong shape, a config whose parts disagree, and prompts
that are not a list of str. Also: a checkpoint's float64 tensors load into the float32 module."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.checkpoint import check_state, load_state_dict_strict
from hyperlora_core.models.config import DenoiserConfig, ModelConfig, VAEConfig
from hyperlora_core.models.text_config import check_texts


def _refusal(expected, state, what="denoiser") -> InputError:
    with pytest.raises(InputError) as err:
        check_state(expected, state, "ckpt.pt", what)
    return err.value


def test_missing_keys_are_listed_eight_at_a_time_with_a_count_of_the_rest():
    expected = {f"k{i}": torch.zeros(2, 3) for i in range(10)}
    err = _refusal(expected, {})
    listed = ", ".join(f"k{i} (2, 3)" for i in range(8))
    assert err.problem == f"checkpoint does not match the denoiser: 10 missing key(s): {listed}, ... (2 more)"
    assert (err.source, err.field, err.expected, err.found) == ("ckpt.pt", "k0", "a tensor of shape (2, 3)",
                                                               "no such key")
    eight = {f"k{i}": torch.zeros(2, 3) for i in range(8)}
    assert _refusal(eight, {}).problem == f"checkpoint does not match the denoiser: 8 missing key(s): {listed}"


def test_an_unexpected_key_is_named_with_its_shape_and_each_category_is_joined_by_semicolons():
    expected = {"a": torch.zeros(2), "b": torch.zeros(3)}
    err = _refusal(expected, {"a": torch.zeros(4), "x": torch.zeros(5, 1), "y": torch.zeros(1)}, what="VAE")
    assert err.problem == ("checkpoint does not match the VAE: 1 missing key(s): b (3); 2 unexpected key(s): "
                           "x (5, 1), y (1); 1 shape mismatch(es): a expected (2) found (4)")
    assert (err.field, err.expected, err.found) == ("a", "shape (2)", "shape (4)")  # a shape mismatch is named first
    only_extra = _refusal(expected, {**expected, "x": torch.zeros(5, 1), "y": torch.zeros(1)}, what="VAE")
    assert (only_extra.field, only_extra.expected, only_extra.found) == ("x", "no such key in the VAE",
                                                                       "a tensor of shape (5, 1)")


def test_float64_checkpoint_tensors_load_as_the_modules_float32():
    module = torch.nn.Linear(3, 2)
    state = {"weight": torch.arange(6, dtype=torch.float64).reshape(2, 3), "bias": torch.tensor([0.5, -1.0],
                                                                                                 dtype=torch.float64)}
    load_state_dict_strict(module, state, "ckpt.pt")
    assert module.weight.dtype == torch.float32 and torch.equal(module.weight, state["weight"].float())
    assert torch.equal(module.bias, torch.tensor([0.5, -1.0]))


@pytest.mark.parametrize("which", ["mean", "std"])
def test_a_normalisation_vector_of_the_wrong_shape_is_named(which):
    with pytest.raises(InputError) as err:
        ModelBundle.create(ModelConfig.embedded(), **{which: torch.zeros(262)})
    assert str(err.value) == f"{which}: normalisation vector has the wrong shape; expected (263,); found (262,)"


def test_normalisation_vectors_are_kept_as_float32_and_the_text_encoder_as_given():
    marker = object()
    cfg = ModelConfig.embedded()
    bundle = ModelBundle.create(cfg, mean=np.full(263, 0.25), std=np.full(263, 2.0))
    assert bundle.mean.dtype == torch.float32 and bundle.std.dtype == torch.float32
    kept = ModelBundle(cfg, bundle.vae, bundle.denoiser, bundle.style_encoder, bundle.hyperlora, text_encoder=marker)
    assert kept.text_encoder is marker


def test_a_config_whose_denoiser_reads_another_latent_width_is_refused():
    with pytest.raises(InputError) as err:
        ModelConfig(vae=VAEConfig(latent_dim=16), denoiser=DenoiserConfig(latent_dim=8))
    assert str(err.value) == ("ModelConfig: invalid model config value; field denoiser.latent_dim; expected the VAE "
                              "latent width 16; found 8")


def test_prompts_must_be_a_list_of_str():
    with pytest.raises(TypeError, match=r"^encode\(\) takes a list of prompts, not a single str \(wrap it: "
                                        r"\[text\]\)$"):
        check_texts("a person walks")
    with pytest.raises(TypeError, match=r"^encode\(\) prompts must be str; item 1 is int$"):
        check_texts(["a person walks", 3, None])
    assert check_texts(("a", "b")) == ["a", "b"]
