"""The one config mechanism: every typed config round-trips through plain JSON and refuses what it does not know."""
from __future__ import annotations

import dataclasses
import json

import pytest

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.errors import InputError
from hyperlora_core.judges.classifier import StyleClassifierConfig
from hyperlora_core.judges.evaluator import EvaluatorConfig
from hyperlora_core.models.config import (DenoiserConfig, DiffusionConfig, HyperLoRAConfig, ModelConfig,
                                          StyleEncoderConfig, VAEConfig)
from hyperlora_core.models.text_config import TextEncoderConfig
from hyperlora_core.training.loop import LoopConfig
from hyperlora_core.training.recipe import RECIPES
from hyperlora_core.training.stages import AdapterTrainConfig, DenoiserTrainConfig, VAETrainConfig
from hyperlora_core.typed_config import TypedConfig

CONFIGS = [VAEConfig(), DenoiserConfig(), StyleEncoderConfig(), HyperLoRAConfig(), DiffusionConfig(zero_terminal_snr=True),
           TextEncoderConfig(), ModelConfig.embedded(), ModelConfig.salad(), SamplerConfig(w_text=3.0),
           StyleClassifierConfig(num_classes=5), EvaluatorConfig(), LoopConfig(steps=6, cycles=2),
           VAETrainConfig(), DenoiserTrainConfig(), AdapterTrainConfig(),
           RECIPES["embedded"].denoiser, RECIPES["embedded-rope"].model, RECIPES["embedded-x0-midt"].denoiser]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: type(c).__name__)
def test_every_config_round_trips_through_json(cfg):
    assert isinstance(cfg, TypedConfig)
    text = json.dumps(cfg.to_dict())
    assert type(cfg).from_dict(json.loads(text)) == cfg


@dataclasses.dataclass(frozen=True)
class Inner(TypedConfig):
    a: int = 1
    late: str = "old"
    WRITTEN_WHEN_SET = ("late",)


@dataclasses.dataclass(frozen=True)
class Outer(TypedConfig):
    inner: Inner = dataclasses.field(default_factory=Inner)
    items: tuple = (1, 2)


def test_a_field_added_later_is_written_only_when_set_even_inside_another_config():
    assert Outer().to_dict() == {"inner": {"a": 1}, "items": [1, 2]}
    changed = Outer(Inner(late="new"))
    assert changed.to_dict() == {"inner": {"a": 1, "late": "new"}, "items": [1, 2]}
    assert Outer.from_dict(changed.to_dict()) == changed and Outer.from_dict(Outer().to_dict()) == Outer()


def test_nested_configs_name_the_path_of_an_unknown_key():
    d = ModelConfig.embedded().to_dict()
    d["denoiser"]["widht"] = 64
    with pytest.raises(InputError) as err:
        ModelConfig.from_dict(d)
    assert err.value.source == "ModelConfig.denoiser" and err.value.field == "widht"
    with pytest.raises(InputError, match="not a mapping"):
        SamplerConfig.from_dict(["steps", 3])
    with pytest.raises(InputError) as err:
        DenoiserTrainConfig.from_dict({"loop": {"stepz": 3}})
    assert err.value.source == "DenoiserTrainConfig.loop" and err.value.field == "stepz"


def test_json_lists_come_back_as_the_tuples_they_were():
    vae = VAEConfig.from_dict(json.loads(json.dumps(VAEConfig().to_dict())))
    assert vae.contact_joints == (7, 10, 8, 11) and isinstance(vae.contact_joints, tuple)


def test_replace_validates_again_and_configs_stay_frozen():
    cfg = DenoiserConfig()
    assert cfg.replace(n_layers=3).n_layers == 3
    with pytest.raises(InputError) as err:
        cfg.replace(n_layers=4)
    assert err.value.field == "n_layers"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.width = 3  # type: ignore[misc]


@pytest.mark.parametrize("make, field", [
    (lambda: StyleEncoderConfig(hidden_dim=0), "hidden_dim"),
    (lambda: StyleClassifierConfig(num_classes=True), "num_classes"),
    (lambda: EvaluatorConfig(width=-1), "width"),
])
def test_shared_checks_name_the_class_and_the_field(make, field):
    with pytest.raises(InputError) as err:
        make()
    assert err.value.field == field and "positive int" in str(err.value)
