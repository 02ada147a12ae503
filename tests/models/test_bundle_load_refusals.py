"""Every refusal of ``ModelBundle.load``, as the user reads it: what file, what was wrong, what was expected, what was
found. A bundle is refused before any weights are trusted: no config, a config that is not an object with hashes,
an older or unknown format (format 1 says why it cannot load), weights or normalisation that differ from the
record, and latent statistics that are incomplete or unusable."""
from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import save_file

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import BUNDLE_FORMAT, ModelBundle
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.models.tensor_file import file_sha256


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("bundle") / "b"
    ModelBundle.create(ModelConfig.embedded(), seed=0).save(folder)
    return folder


@pytest.fixture
def copy(saved, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(saved, out)
    return out


def _edit(folder, change):
    doc = json.loads((folder / "config.json").read_text())
    change(doc)
    (folder / "config.json").write_text(json.dumps(doc))


def _refusal(folder) -> str:
    with pytest.raises(InputError) as err:
        ModelBundle.load(folder)
    return str(err.value)


def test_a_folder_without_config_json_is_not_a_bundle(tmp_path):
    assert _refusal(tmp_path) == (f"{tmp_path}/config.json: not a model bundle; expected a directory written by "
                                  "ModelBundle.save; found no config.json")


@pytest.mark.parametrize("doc, found", [([1, 2], "list"), ({"config": {}}, "dict"), ({"hashes": [1]}, "dict")])
def test_a_config_that_is_not_an_object_with_hashes_is_refused(copy, doc, found):
    (copy / "config.json").write_text(json.dumps(doc))
    assert _refusal(copy) == (f"{copy}/config.json: unreadable bundle config; field hashes; "
                              f"expected an object with config and hashes; found {found}")


def test_a_config_that_is_not_json_names_the_file_and_the_parse_error(copy):
    (copy / "config.json").write_text("{not json")
    msg = _refusal(copy)
    assert msg.startswith(f"{copy}/config.json: unreadable bundle config; expected a JSON object; found "
                          "JSONDecodeError: ")


def test_format_1_says_why_it_cannot_load_and_other_formats_name_the_one_expected(copy):
    _edit(copy, lambda d: d.update(format=1))
    assert _refusal(copy) == (
        f"{copy}/config.json: unsupported bundle format (format 1: the denoiser's timestep embedding was not "
        "SALAD's, and the schedule was not recorded; retrain it with jobs/train.py); field format; "
        f"expected {BUNDLE_FORMAT}; found 1")
    _edit(copy, lambda d: d.update(format=7))
    assert _refusal(copy) == (f"{copy}/config.json: unsupported bundle format; field format; "
                              f"expected {BUNDLE_FORMAT}; found 7")
    _edit(copy, lambda d: d.pop("format"))
    assert _refusal(copy).endswith(f"; field format; expected {BUNDLE_FORMAT}; found None")


def test_weights_that_differ_from_the_record_are_named_with_both_hashes(copy):
    _edit(copy, lambda d: d["hashes"].update(denoiser="0" * 64))
    actual = file_sha256(copy / "denoiser.safetensors")
    assert _refusal(copy) == (f"{copy}/denoiser.safetensors: weights differ from the bundle's record; "
                              f"field hashes.denoiser; expected {'0' * 64}; found {actual}")


def test_a_changed_or_missing_normalisation_file_is_refused(copy):
    _edit(copy, lambda d: d["hashes"].update(normalization="f" * 64))
    expected = (f"{copy}/normalization.safetensors: normalisation file missing or changed; field "
                f"hashes.normalization; expected {'f' * 64}; found a different or missing file")
    assert _refusal(copy) == expected
    (copy / "normalization.safetensors").unlink()
    assert _refusal(copy) == expected


def _write_stats(folder, **tensors):
    path = folder / "normalization.safetensors"
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(path))
    _edit(folder, lambda d: d["hashes"].update(normalization=file_sha256(path)))
    return path


def test_latent_statistics_must_come_as_a_pair_of_usable_tensors(copy):
    base = {"mean": torch.zeros(263), "std": torch.ones(263)}
    path = _write_stats(copy, **base, latent_mean=torch.zeros(7, 16))
    assert _refusal(copy) == (f"{path}: latent statistics are incomplete; expected both latent_mean and latent_std, "
                              "or neither; found latent_mean, mean, std")
    path = _write_stats(copy, **base, latent_mean=torch.zeros(7, 3), latent_std=torch.ones(7, 3))
    latent_dim = ModelConfig.embedded().vae.latent_dim
    assert _refusal(copy) == (f"{path}: unusable latent statistics; found STVAE.set_latent_stats: latent_mean must "
                              f"be a finite [7, {latent_dim}] tensor, found [7, 3]")
    _write_stats(copy, **base, latent_mean=torch.full((7, latent_dim), 0.5), latent_std=torch.full((7, latent_dim), 2.0))
    loaded = ModelBundle.load(copy)
    assert torch.equal(loaded.vae.latent_mean, torch.full((7, latent_dim), 0.5))
    assert torch.equal(loaded.vae.latent_std, torch.full((7, latent_dim), 2.0))


def test_normalisation_takes_features_to_unit_scale_and_back(saved):
    bundle = ModelBundle.load(saved)
    bundle.mean = torch.linspace(-1.0, 1.0, 263)
    bundle.std = torch.linspace(0.5, 2.0, 263)
    x = torch.randn(2, 4, 263, dtype=torch.float64)
    z = bundle.normalize(x)
    assert z.dtype == torch.float64
    assert torch.allclose(z, (x - bundle.mean.double()) / bundle.std.double())
    assert torch.allclose(bundle.denormalize(z), x)


def test_a_loaded_bundle_keeps_the_text_encoder_it_was_given(saved):
    marker = object()
    assert ModelBundle.load(saved, text_encoder=marker).text_encoder is marker


def test_a_config_json_without_the_model_config_is_refused_by_the_first_part_that_differs(copy):
    _edit(copy, lambda d: d.pop("config"))
    with pytest.raises(InputError) as err:
        ModelBundle.load(copy)
    assert err.value.problem == "model config differs from the bundle config" and err.value.field == "vae"
