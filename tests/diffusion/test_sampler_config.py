"""SamplerConfig's edges: what it accepts at each bound, and each refusal by its full message."""
from __future__ import annotations

import re

import pytest

from hyperlora_core.diffusion.config import SamplerConfig


@pytest.mark.parametrize("changes, message", [
    ({"steps": 0}, "SamplerConfig.steps: expected a positive int, found 0"),
    ({"steps": True}, "SamplerConfig.steps: expected a positive int, found True"),
    ({"steps": 2.0}, "SamplerConfig.steps: expected a positive int, found 2.0"),
    ({"guidance_start": 0.6, "guidance_end": 0.5},
     "SamplerConfig guidance window: expected 0 <= guidance_start <= guidance_end <= 1, found start=0.6 end=0.5"),
    ({"guidance_end": 1.5},
     "SamplerConfig guidance window: expected 0 <= guidance_start <= guidance_end <= 1, found start=0.0 end=1.5"),
    ({"eps": 0.0}, "SamplerConfig.eps: expected > 0, found 0.0"),
    ({"guidance_lambda": -0.5}, "SamplerConfig.guidance_lambda: expected >= 0, found -0.5"),
    ({"foot_lambda": -1.0}, "SamplerConfig.foot_lambda: expected >= 0, found -1.0"),
    ({"steps_offset": -1}, "SamplerConfig.steps_offset: expected an int >= 0, found -1"),
    ({"steps_offset": 1.0}, "SamplerConfig.steps_offset: expected an int >= 0, found 1.0"),
    ({"guidance_rule": "smoodi"}, "SamplerConfig.guidance_rule: expected one of ('paper', 'reference'), found 'smoodi'"),
    ({"inversion_start": "noise"},
     "SamplerConfig.inversion_start: expected one of ('reference', 'clean'), found 'noise'"),
    ({"inversion_condition": "style"},
     "SamplerConfig.inversion_condition: expected one of ('uncond', 'text'), found 'style'"),
])
def test_each_bad_setting_is_refused_by_name_with_what_was_found(changes, message):
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        SamplerConfig(**changes)


def test_the_bounds_themselves_are_accepted():
    SamplerConfig(steps=1, steps_offset=0, eps=1e-12, guidance_lambda=0.0, foot_lambda=0.0)
    SamplerConfig(guidance_start=1.0, guidance_end=1.0)
    SamplerConfig(guidance_start=0.5, guidance_end=0.5)


def test_the_guidance_window_includes_its_start_and_excludes_its_end():
    cfg = SamplerConfig(steps=10, guidance_start=0.2, guidance_end=0.5)
    assert [k for k in range(10) if cfg.guided_at(k)] == [2, 3, 4]
    empty = SamplerConfig(steps=10, guidance_start=0.5, guidance_end=0.5)
    assert not any(empty.guided_at(k) for k in range(10))


def test_text_guidance_start_picks_each_steps_weight_and_is_written_only_when_set():
    assert [SamplerConfig(steps=4, w_text=4.0, text_guidance_start=0.3).text_weight_at(k) for k in range(4)] == \
        [1.0, 1.0, 4.0, 4.0]  # step 1 is at 0.25 < 0.3
    # shards record the sampler's to_dict(): an output written before the setting existed still resumes
    assert "text_guidance_start" not in SamplerConfig().to_dict()
    set_ = SamplerConfig(text_guidance_start=0.25)
    assert set_.to_dict()["text_guidance_start"] == 0.25 and SamplerConfig.from_dict(set_.to_dict()) == set_
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=rf"SamplerConfig.text_guidance_start: expected 0 <= start <= 1, "
                                             rf"found {bad!r}"):
            SamplerConfig(text_guidance_start=bad)
