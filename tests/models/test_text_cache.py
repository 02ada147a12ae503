"""The per-prompt text cache: what it keeps in memory and on disk, what it refuses, and when it re-encodes.

The inner encoder here is a small table-driven one (``TableEncoder``), so each test controls the token count,
the padding and the dtypes the cache must cope with; tests/models/test_text.py runs the cache on MiniLM."""
from __future__ import annotations

import hashlib
import json

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from hyperlora_core.errors import InputError
from hyperlora_core.models.text_cache import CachedTextEncoder

DIM, MAX_TOKENS = 4, 6


class TableEncoder:
    """Tokens: word count of the prompt, each row a function of the prompt and the row; zero padding unless
    ``pad`` is given. Records every batch it is asked to encode."""

    name, dim, max_tokens = "table", DIM, MAX_TOKENS

    def __init__(self, weights_id="table-v1", pad=0.0, dtype=torch.float32, mask_dtype=torch.bool):
        self.weights_id, self.pad, self.dtype, self.mask_dtype = weights_id, pad, dtype, mask_dtype
        self.calls = []

    def rows(self, text):
        return max(1, min(MAX_TOKENS - 1, len(text.split())))

    def encode(self, texts):
        self.calls.append(list(texts))
        tok = torch.full((len(texts), MAX_TOKENS, DIM), self.pad, dtype=torch.float64)
        msk = torch.zeros(len(texts), MAX_TOKENS, dtype=torch.bool)
        for i, t in enumerate(texts):
            n = self.rows(t)
            seed = int(hashlib.sha256(t.encode()).hexdigest()[:8], 16)
            tok[i, :n] = torch.arange(n * DIM, dtype=torch.float64).reshape(n, DIM) + seed % 97
            msk[i, :n] = True
        return tok.to(self.dtype), msk.to(self.mask_dtype)


WALK, WAVE, CAFE = "a person walks forward", "someone waves", "a person walks to the café — slowly"


def _key(text, enc=TableEncoder()):
    payload = json.dumps([enc.name, enc.weights_id, enc.max_tokens, text], ensure_ascii=False)
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def test_the_memory_cache_holds_4096_prompts_by_default_and_refuses_other_sizes():
    assert CachedTextEncoder(TableEncoder()).max_items == 4096
    for bad in (-1, True, 1.5, "8"):
        with pytest.raises(ValueError) as err:
            CachedTextEncoder(TableEncoder(), max_items=bad)
        assert str(err.value) == f"max_items must be an int >= 0, got {bad!r}"


def test_max_items_0_turns_the_memory_cache_off_and_1_keeps_the_last_prompt():
    off_inner = TableEncoder()
    off = CachedTextEncoder(off_inner, max_items=0)
    off.encode([WALK])
    off.encode([WALK])
    assert off_inner.calls == [[WALK], [WALK]] and off.cache_info() == {"hits": 0, "disk_hits": 0, "misses": 2, "size": 0}
    one_inner = TableEncoder()
    one = CachedTextEncoder(one_inner, max_items=1)
    one.encode([WALK])
    one.encode([WALK])
    one.encode([WAVE])  # evicts WALK
    one.encode([WALK])
    assert one_inner.calls == [[WALK], [WAVE], [WALK]]
    assert one.cache_info() == {"hits": 1, "disk_hits": 0, "misses": 3, "size": 1}


def test_each_hit_counts_once():
    cache = CachedTextEncoder(TableEncoder())
    assert cache.cache_info() == {"hits": 0, "disk_hits": 0, "misses": 0, "size": 0}
    cache.encode([WALK, WAVE])
    cache.encode([WALK, WALK, WAVE])  # a prompt repeated within a batch is looked up once
    assert cache.cache_info() == {"hits": 2, "disk_hits": 0, "misses": 2, "size": 2}


def test_zero_padding_is_stored_as_the_real_tokens_only_and_other_padding_whole():
    cache = CachedTextEncoder(TableEncoder())
    cache.encode([WALK])
    tok, msk = cache._lru[WALK]
    assert tuple(tok.shape) == (4, DIM) and int(msk.sum()) == 4 and tuple(msk.shape) == (MAX_TOKENS,)
    padded = CachedTextEncoder(TableEncoder(pad=0.5))
    out, _ = padded.encode([WALK])
    assert tuple(padded._lru[WALK][0].shape) == (MAX_TOKENS, DIM)
    again, _ = padded.encode([WALK])
    assert torch.equal(out, again) and float(again[0, -1, 0]) == 0.5  # the padding comes back as it was


def test_output_is_float32_tokens_and_bool_masks_whatever_the_inner_encoder_returns():
    inner = TableEncoder(dtype=torch.float64, mask_dtype=torch.int64)
    tok, msk = CachedTextEncoder(inner).encode([WALK, WAVE])
    ref_tok, ref_msk = TableEncoder().encode([WALK, WAVE])
    assert tok.dtype == torch.float32 and msk.dtype == torch.bool
    assert torch.equal(tok, ref_tok) and torch.equal(msk, ref_msk)


@pytest.mark.parametrize("bad_tokens", [True, False])
def test_an_inner_encoder_of_the_wrong_shape_is_refused_by_name(bad_tokens):
    class Wrong(TableEncoder):
        def encode(self, texts):
            tok, msk = super().encode(texts)
            return (tok[:, :-1], msk) if bad_tokens else (tok, msk[:, :-1])

    with pytest.raises(RuntimeError) as err:
        CachedTextEncoder(Wrong()).encode([WALK, WAVE])
    shapes = "(2, 5, 4)/(2, 6)" if bad_tokens else "(2, 6, 4)/(2, 5)"
    assert str(err.value) == f"Wrong.encode returned {shapes}, expected (2, 6, 4)"


@pytest.mark.parametrize("wid", [None, "", 123])
def test_a_disk_cache_needs_a_non_empty_string_weights_id(tmp_path, wid):
    class Anonymous(TableEncoder):
        pass

    with pytest.raises(TypeError) as err:
        CachedTextEncoder(Anonymous(weights_id=wid), cache_dir=tmp_path)
    assert str(err.value) == "an on-disk text cache needs inner.weights_id (a str); Anonymous has none"


def test_the_disk_cache_creates_nested_folders_and_refuses_a_file_in_their_place(tmp_path):
    CachedTextEncoder(TableEncoder(), cache_dir=tmp_path / "a" / "b" / "c")
    assert (tmp_path / "a" / "b" / "c").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError) as err:
        CachedTextEncoder(TableEncoder(), cache_dir=blocker / "sub")
    assert str(err.value).startswith(f"{blocker / 'sub'}: cannot create the text cache directory; "
                                     "expected a writable directory; found ")
    assert str(err.value).split("; found ")[1].startswith(("FileExistsError: ", "NotADirectoryError: "))


def test_entries_are_named_by_the_sha256_of_encoder_weights_length_and_prompt_and_carry_their_metadata(tmp_path):
    CachedTextEncoder(TableEncoder(), cache_dir=tmp_path).encode([CAFE])
    key = _key(CAFE)
    path = tmp_path / key[:2] / f"{key}.safetensors"
    assert [p.relative_to(tmp_path) for p in tmp_path.rglob("*.safetensors")] == [path.relative_to(tmp_path)]
    with safe_open(str(path), framework="pt") as fh:
        assert fh.metadata() == {"prompt": CAFE, "encoder": "table", "weights_id": "table-v1", "max_tokens": "6",
                                 "format": "hyperlora-text-cache/1"}
        assert tuple(fh.get_tensor("tokens").shape) == (TableEncoder().rows(CAFE), DIM)


def test_a_disk_entry_read_once_is_then_served_from_memory(tmp_path):
    CachedTextEncoder(TableEncoder(), cache_dir=tmp_path).encode([WALK])
    inner = TableEncoder()
    cache = CachedTextEncoder(inner, cache_dir=tmp_path)
    first, _ = cache.encode([WALK])
    second, _ = cache.encode([WALK])
    assert inner.calls == [] and torch.equal(first, second)
    assert cache.cache_info() == {"hits": 1, "disk_hits": 1, "misses": 0, "size": 1}


def _plant(tmp_path, text, tokens, mask, **meta):
    key = _key(text)
    (tmp_path / key[:2]).mkdir(parents=True, exist_ok=True)
    doc = {"prompt": text, "encoder": "table", "weights_id": "table-v1", "max_tokens": "6",
           "format": "hyperlora-text-cache/1", **meta}
    save_file({"tokens": tokens, "mask": mask}, str(tmp_path / key[:2] / f"{key}.safetensors"), metadata=doc)


GOOD_TOK = torch.ones(2, DIM)
GOOD_MSK = torch.tensor([True, True, False, False, False, False])


@pytest.mark.parametrize("tokens, mask, meta", [
    (GOOD_TOK, GOOD_MSK, {"prompt": "another prompt"}),
    (GOOD_TOK, GOOD_MSK, {"encoder": "other"}),
    (GOOD_TOK, GOOD_MSK, {"weights_id": "table-v0"}),
    (GOOD_TOK.double(), GOOD_MSK, {}),
    (GOOD_TOK, GOOD_MSK.to(torch.uint8), {}),
    (GOOD_TOK, GOOD_MSK[:5], {}),
    (GOOD_TOK.reshape(-1), GOOD_MSK, {}),
    (torch.ones(2, DIM + 1), GOOD_MSK, {}),
    (torch.ones(MAX_TOKENS + 1, DIM), GOOD_MSK, {}),
], ids=["prompt", "encoder", "weights", "float64", "mask-dtype", "mask-length", "1-d", "width", "too-long"])
def test_a_disk_entry_that_does_not_match_is_re_encoded_and_replaced(tmp_path, tokens, mask, meta):
    _plant(tmp_path, WALK, tokens, mask, **meta)
    inner = TableEncoder()
    out, _ = CachedTextEncoder(inner, cache_dir=tmp_path).encode([WALK])
    assert inner.calls == [[WALK]] and torch.equal(out, TableEncoder().encode([WALK])[0].float())
    again = TableEncoder()
    CachedTextEncoder(again, cache_dir=tmp_path).encode([WALK])
    assert again.calls == []  # the replacement is read back


def test_a_disk_entry_of_exactly_max_tokens_rows_is_used(tmp_path):
    full = torch.full((MAX_TOKENS, DIM), 2.0)
    _plant(tmp_path, WALK, full, torch.ones(MAX_TOKENS, dtype=torch.bool))
    inner = TableEncoder()
    out, msk = CachedTextEncoder(inner, cache_dir=tmp_path).encode([WALK])
    assert inner.calls == [] and torch.equal(out[0], full) and bool(msk.all())


def test_an_entry_that_cannot_be_written_names_the_problem(tmp_path):
    key = _key(WALK)
    (tmp_path / key[:2]).write_text("a file where the entry's folder goes")
    with pytest.raises(InputError) as err:
        CachedTextEncoder(TableEncoder(), cache_dir=tmp_path).encode([WALK])
    assert str(err.value).startswith(f"{tmp_path / key[:2] / key}.safetensors: cannot write text-cache entry; "
                                     "expected a writable location; found ")
