"""``load_text_encoder``: what it builds from a config (or any object with a config's fields), and each refusal by
its full message."""
from __future__ import annotations

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.models.text import CachedTextEncoder, MiniLMTextEncoder, TextEncoderConfig, load_text_encoder
from hyperlora_core.models.text_hf import minilm_model_dir


class Duck:
    """Only the fields a caller set; the factory reads each with a default."""

    def __init__(self, **fields):
        self.__dict__.update(fields)


def test_the_factory_passes_length_memory_size_and_disk_cache_through(tmp_path):
    enc = load_text_encoder(TextEncoderConfig(max_tokens=12, cache_dir=str(tmp_path / "c")), max_items=3)
    assert isinstance(enc, CachedTextEncoder) and isinstance(enc.inner, MiniLMTextEncoder)
    assert enc.max_tokens == 12 and enc.max_items == 3 and enc.cache_dir == tmp_path / "c"
    assert enc.inner.device.type == "cpu" and enc.name == "all-MiniLM-L6-v2"


def test_a_config_object_without_the_optional_fields_gets_77_tokens_and_no_disk_cache():
    enc = load_text_encoder(Duck(kind="minilm"))
    assert enc.max_tokens == 77 and enc.cache_dir is None and enc.max_items == 4096


def test_a_minilm_path_is_used_instead_of_the_packaged_weights():
    enc = load_text_encoder(TextEncoderConfig(path=str(minilm_model_dir()), max_tokens=8))
    assert enc.name == f"bert:{minilm_model_dir().name}" and enc.max_tokens == 8


def test_an_unknown_or_missing_kind_is_refused_by_name():
    with pytest.raises(InputError) as err:
        load_text_encoder(Duck(kind="bert"))
    assert str(err.value) == "text_encoder.kind: unknown text encoder kind; expected 'minilm' or 'clip'; found 'bert'"
    with pytest.raises(InputError, match="found None$"):
        load_text_encoder(Duck())


def test_clip_without_a_directory_is_refused():
    with pytest.raises(InputError) as err:
        load_text_encoder(TextEncoderConfig(kind="clip"))
    assert str(err.value) == ("text_encoder.path: kind 'clip' needs a local model directory; expected a path to a CLIP "
                              "directory (e.g. a copy of openai/clip-vit-base-patch32); found None")


def test_a_width_other_than_the_encoder_s_is_refused_naming_the_model():
    with pytest.raises(InputError) as err:
        load_text_encoder(TextEncoderConfig(dim=512))
    assert str(err.value) == (f"{minilm_model_dir()}: text encoder width does not match the config; field "
                              "text_encoder.dim; expected 512; found 384 (all-MiniLM-L6-v2)")
    path = str(minilm_model_dir())
    with pytest.raises(InputError) as err:
        load_text_encoder(TextEncoderConfig(path=path, dim=256))
    assert str(err.value).startswith(f"{path}: text encoder width does not match the config;")
    assert load_text_encoder(Duck(kind="minilm", dim=384)).dim == 384
    assert load_text_encoder(Duck(kind="minilm", dim="384")).dim == 384  # a width read from text compares as int
