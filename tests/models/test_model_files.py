"""A module's file pair (``save_model`` / ``load_model``): each refusal by its full message, and the edges that load."""
from __future__ import annotations

import json

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.checkpoint import MODEL_KINDS, load_model, save_model
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.models.hyperlora import HyperLoRA
from hyperlora_core.models.style_encoder import StyleEncoder

CFG = ModelConfig.embedded()


@pytest.fixture()
def encoder_files(tmp_path):
    torch.manual_seed(0)
    save_model(StyleEncoder(CFG.style_encoder), CFG.style_encoder, tmp_path, "enc")
    return tmp_path


def _edit(folder, name, change):
    path = folder / f"{name}.json"
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(change(doc)))
    return path


def test_a_missing_half_of_the_pair_names_the_file_and_its_writer(encoder_files):
    (encoder_files / "enc.safetensors").unlink()
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc")
    assert str(err.value) == (f"{encoder_files / 'enc.safetensors'}: model file not found; "
                              "expected a file written by save_model; found no such file")
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "absent")
    assert str(err.value) == (f"{encoder_files / 'absent.json'}: model file not found; "
                              "expected a file written by save_model; found no such file")


def test_an_unknown_kind_is_refused_with_the_known_ones(encoder_files):
    path = _edit(encoder_files, "enc", lambda d: {**d, "kind": "banana"})
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc")
    assert str(err.value) == (f"{path}: wrong model kind; field kind; expected one of {sorted(MODEL_KINDS)}; "
                              "found 'banana'")


def test_a_known_kind_other_than_the_expected_one_is_refused(encoder_files):
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc", expect_kind="denoiser")
    assert str(err.value) == f"{encoder_files / 'enc.json'}: wrong model kind; field kind; expected denoiser; found 'style_encoder'"
    assert isinstance(load_model(encoder_files, "enc", expect_kind="style_encoder"), StyleEncoder)
    assert isinstance(load_model(encoder_files, "enc"), StyleEncoder)  # no expectation: any known kind


def test_a_json_that_is_not_an_object_has_no_kind(encoder_files):
    path = encoder_files / "enc.json"
    path.write_text("[1, 2]")
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc")
    assert str(err.value) == f"{path}: wrong model kind; field kind; expected one of {sorted(MODEL_KINDS)}; found None"


@pytest.mark.parametrize("config, found", [(None, "no config key"), ([1], "list"), ("x", "str")])
def test_a_missing_config_is_refused_not_defaulted(encoder_files, config, found):
    path = _edit(encoder_files, "enc", lambda d: {k: v for k, v in d.items() if k != "config"} if config is None
                 else {**d, "config": config})
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc")
    assert str(err.value) == (f"{path}: model config missing; field config; expected a JSON object of sizes; "
                              f"found {found}")


def test_hyperlora_sizes_are_read_back_and_refused_when_missing_or_not_positive(tmp_path):
    torch.manual_seed(0)
    one = HyperLoRA(CFG.hyperlora, 1, 3, 1)  # the smallest sizes there are: one FiLM of one output
    save_model(one, CFG.hyperlora, tmp_path, "h")
    back = load_model(tmp_path, "h", expect_kind="hyperlora")
    assert (back.num_films, back.film_in, back.film_out) == (1, 3, 1)
    for edit, found in ((lambda d: {**d, "film_in": 0}, "[1, 0, 1]"),
                        (lambda d: {k: v for k, v in d.items() if k != "num_films"}, "[None, 3, 1]"),
                        (lambda d: {**d, "film_out": 1.0}, "[1, 3, 1.0]")):
        save_model(one, CFG.hyperlora, tmp_path / "e", "h")
        path = _edit(tmp_path / "e", "h", edit)
        with pytest.raises(InputError) as err:
            load_model(tmp_path / "e", "h")
        assert str(err.value) == (f"{path}: HyperLoRA sizes missing; field num_films/film_in/film_out; "
                                  f"expected three positive ints; found {found}")


def test_weights_that_do_not_fit_the_json_s_sizes_are_refused_naming_the_weights_file(encoder_files):
    _edit(encoder_files, "enc", lambda d: {**d, "config": {**d["config"], "num_layers": d["config"]["num_layers"] + 1}})
    with pytest.raises(InputError) as err:
        load_model(encoder_files, "enc")
    assert str(err.value).startswith(f"{encoder_files / 'enc.safetensors'}: checkpoint does not match the StyleEncoder: ")
