"""A bundle directory as files: nested folders are made, config.json is written to be diffed, and a bundle whose
components disagree with its own config is refused by the component's name."""
from __future__ import annotations

import json

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig

CFG = ModelConfig.embedded()


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("bundle") / "a" / "b"  # parents made by save
    ModelBundle.create(CFG, seed=0).save(folder)
    return folder


def test_config_json_is_indented_by_two_with_sorted_keys(saved):
    text = (saved / "config.json").read_text()
    assert text == json.dumps(json.loads(text), indent=2, sort_keys=True) + "\n"
    assert text.startswith('{\n  "config": {') and list(json.loads(text)) == sorted(json.loads(text))


@pytest.mark.parametrize("part, key, value", [("vae", "dropout", 0.3), ("denoiser", "dropout", 0.3),
                                              ("style_encoder", "num_layers", 3), ("hyperlora", "rank", 4)])
def test_a_component_whose_config_is_not_the_bundle_s_is_refused_by_name(saved, tmp_path, part, key, value):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(saved, copy)
    doc = json.loads((copy / "config.json").read_text())
    have = dict(doc["config"][part])
    doc["config"][part][key] = value
    (copy / "config.json").write_text(json.dumps(doc))
    want = getattr(ModelConfig.from_dict(doc["config"]), part).to_dict()
    found = getattr(CFG, part).to_dict()
    assert have[key] != value
    with pytest.raises(InputError) as err:
        ModelBundle.load(copy)
    assert str(err.value) == (f"{part}.json: model config differs from the bundle config; field {part}; "
                              f"expected {want}; found {found}")
