"""Job configuration: one source of defaults, every value checked on construction, identities that tell runs apart."""
from __future__ import annotations

import json

import pytest

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.config import RUNTIME_KEYS, AugmentConfig, JobConfig, TransferConfig, identity_diff


# ---- defaults ------------------------------------------------------------------------------------

def test_defaults_are_the_documented_ones():
    cfg = AugmentConfig()
    assert (cfg.out, cfg.weights, cfg.corpus, cfg.style_source, cfg.prompt_source) == \
        ("out/augment", "embedded", "out/corpus", "embedded", "embedded")
    assert (cfg.batch_size, cfg.shard_size, cfg.variants, cfg.default_frames, cfg.min_style_frames) == \
        (16, 64, 1, 120, 40)
    assert cfg.sampler == SamplerConfig() and cfg.sampler_config() == SamplerConfig()
    assert cfg.cache_dir() == "out/augment/cache"
    transfer = TransferConfig()
    assert transfer.out == "out/transfer" and transfer.source == "embedded" and transfer.text is None
    assert not hasattr(transfer, "variants") and isinstance(transfer, JobConfig)


def test_direct_construction_is_checked_and_normalised():
    assert AugmentConfig(batch_size=8.0).batch_size == 8
    assert type(AugmentConfig(batch_size=8.0).batch_size) is int
    assert AugmentConfig(cpus_per_actor=2).cpus_per_actor == 2.0
    with pytest.raises(InputError, match="batch_size"):
        AugmentConfig(batch_size=0)


def test_steps_shorthand_overrides_sampler_steps():
    cfg = AugmentConfig(steps=12, sampler=SamplerConfig(steps=40))
    assert cfg.sampler.steps == 40 and cfg.sampler_config().steps == 12
    assert cfg.sampler_config().w_text == 7.5


def test_to_dict_is_json_and_from_dict_restores_it():
    cfg = TransferConfig(sources=3, text="a person walks", steps=10)
    data = json.loads(json.dumps(cfg.to_dict()))
    assert data["sampler"]["w_text"] == 7.5
    assert TransferConfig.from_dict(data) == cfg


# ---- identity ------------------------------------------------------------------------------------

def test_identity_ignores_runtime_settings():
    a = AugmentConfig(prompts=10)
    b = a.replace(out="s3://elsewhere", actors=8, cpus_per_actor=2.0, gpus_per_actor=1.0, threads=4,
                  ray_address="auto", cache="/tmp/cache")
    assert a.identity() == b.identity()
    assert not set(RUNTIME_KEYS) & set(a.identity())
    assert identity_diff(a.identity(), b.identity()) == []


def test_identity_diff_names_what_changed():
    a, b = AugmentConfig(prompts=10), AugmentConfig(prompts=20, sampler=SamplerConfig(w_text=5.0))
    # Field order: the sampler (a JobConfig field) comes before the augment fields.
    assert identity_diff(a.identity(), b.identity()) == ["sampler.w_text: 7.5 -> 5.0", "prompts: 10 -> 20"]
    assert identity_diff({"x": 1}, {"y": None}) == ["x: 1 -> <absent>", "y: <absent> -> null"]


def test_identity_uses_the_steps_that_run():
    assert AugmentConfig(steps=20).identity() == AugmentConfig(sampler=SamplerConfig(steps=20)).identity()
    assert AugmentConfig(steps=20).identity() != AugmentConfig().identity()


def test_identity_tells_the_jobs_apart():
    assert identity_diff(AugmentConfig().identity(), TransferConfig().identity())[0] == \
        'config: "AugmentConfig" -> "TransferConfig"'
