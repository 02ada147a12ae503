"""The precompute cache trusts content, not names: a damaged entry is refused, and precompute rewrites it."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.torch import save as st_save

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.cache import STYLE, TEXT, TensorCache, tensors_digest


def _entry():
    return {"tokens": torch.arange(24, dtype=torch.float32).reshape(2, 3, 4), "mask": torch.tensor([[1, 1, 0]] * 2).bool()}


def test_an_entry_comes_back_as_written_and_counts_as_valid(tmp_path):
    cache = TensorCache(str(tmp_path))
    cache.put(TEXT, "k", _entry(), {"texts": "2"})
    got = cache.get(TEXT, "k")
    assert torch.equal(got["tokens"], _entry()["tokens"]) and torch.equal(got["mask"], _entry()["mask"])
    assert cache.valid(TEXT, "k") and not cache.valid(TEXT, "other") and not cache.valid(STYLE, "k")


def test_flipped_bytes_in_an_entry_are_refused_naming_its_digest(tmp_path):
    cache = TensorCache(str(tmp_path))
    url = cache.put(TEXT, "k", _entry())
    data = bytearray(open(url, "rb").read())
    data[-20] ^= 0xFF  # inside the tensor bytes: safetensors' own header checks cannot see it
    open(url, "wb").write(bytes(data))
    with pytest.raises(InputError, match="damaged cache entry; field sha256; expected [0-9a-f]{64}"):
        cache.get(TEXT, "k")
    assert not cache.valid(TEXT, "k")


def test_an_entry_without_a_digest_is_not_trusted(tmp_path):
    cache = TensorCache(str(tmp_path))
    (tmp_path / TEXT).mkdir()
    (tmp_path / TEXT / "old.safetensors").write_bytes(st_save(_entry()))
    with pytest.raises(InputError, match="unverifiable cache entry"):
        cache.get(TEXT, "old")
    assert not cache.valid(TEXT, "old")


def test_the_digest_sees_names_shapes_dtypes_and_values():
    base = tensors_digest(_entry())
    assert tensors_digest(_entry()) == base
    variants = [{"tokens": _entry()["tokens"].reshape(3, 2, 4), "mask": _entry()["mask"]},
                {"tokens": _entry()["tokens"].double(), "mask": _entry()["mask"]},
                {"tokenz": _entry()["tokens"], "mask": _entry()["mask"]},
                {"tokens": _entry()["tokens"] + 1e-6, "mask": _entry()["mask"]}]
    assert len({tensors_digest(v) for v in variants} | {base}) == 5


def test_precompute_rewrites_a_damaged_style_entry(tmp_path):
    from hyperlora_core.diffusion.config import SamplerConfig
    from hyperlora_core.pipeline.precompute import load_bundle, precompute_style

    bundle = load_bundle("embedded")
    cache = TensorCache(str(tmp_path))
    features = np.random.default_rng(0).normal(size=(60, 263)).astype(np.float32)
    sampler = SamplerConfig(steps=3)
    key, computed = precompute_style(bundle, "h", "ref", features, sampler, cache)
    assert computed and precompute_style(bundle, "h", "ref", features, sampler, cache) == (key, False)
    good = cache.get(STYLE, key)
    url = cache.url(STYLE, key)
    data = bytearray(open(url, "rb").read())
    data[-8] ^= 0x01
    open(url, "wb").write(bytes(data))
    assert precompute_style(bundle, "h", "ref", features, sampler, cache) == (key, True), "recomputed"
    again = cache.get(STYLE, key)
    assert all(torch.equal(again[k], good[k]) for k in good)


def test_a_reference_fit_is_cached_beside_the_hypernetworks_entry_under_its_own_key(tmp_path):
    import dataclasses

    from hyperlora_core.diffusion.config import SamplerConfig
    from hyperlora_core.pipeline.precompute import load_bundle, precompute_style

    bundle = load_bundle("embedded")
    cache = TensorCache(str(tmp_path))
    features = np.random.default_rng(1).normal(size=(48, 263)).astype(np.float32)
    plain = SamplerConfig(steps=3)
    fit = dataclasses.replace(plain, reference_fit_steps=5, reference_fit_batch=1, reference_fit_lr=1e-2)
    key_plain, _ = precompute_style(bundle, "h", "ref", features, plain, cache)
    key_fit, computed = precompute_style(bundle, "h", "ref", features, fit, cache)
    assert computed and key_fit != key_plain
    assert precompute_style(bundle, "h", "ref", features, fit, cache) == (key_fit, False)
    a, b = cache.get(STYLE, key_plain), cache.get(STYLE, key_fit)
    assert torch.equal(a["embedding"], b["embedding"])  # the fit changes the FiLM tables, not f_θ's embedding
    assert a["film"].shape == b["film"].shape and not torch.allclose(a["film"], b["film"])
    from hyperlora_core.pipeline.cache import _metadata

    assert _metadata(open(cache.url(STYLE, key_fit), "rb").read())["reference_fit_steps"] == "5"


def test_a_spliced_fit_reuses_the_whole_fit_so_another_until_refits_nothing(tmp_path, monkeypatch):
    import dataclasses
    import importlib

    gen = importlib.import_module("hyperlora_core.diffusion.generate")  # the module, not the function it exports
    from hyperlora_core.diffusion.config import SamplerConfig
    from hyperlora_core.pipeline.cache import sampler_style_key
    from hyperlora_core.pipeline.precompute import load_bundle, precompute_style

    bundle = load_bundle("embedded")
    cache = TensorCache(str(tmp_path))
    features = np.random.default_rng(2).normal(size=(48, 263)).astype(np.float32)
    whole = SamplerConfig(steps=4, reference_fit_steps=3, reference_fit_batch=1, reference_fit_lr=1e-2)
    half, quarter = (dataclasses.replace(whole, reference_fit_until=f) for f in (0.5, 0.25))
    key_half, computed = precompute_style(bundle, "h", "ref", features, half, cache)
    assert computed and cache.valid(STYLE, sampler_style_key("h", features, whole))  # the whole fit, cached too
    # the spliced entry is what the sampler would make directly
    emb = gen.encode_style_refs(bundle, [features])
    direct = gen.style_film_tables(bundle, gen.make_sampler(bundle, half), [features], emb)[0]
    assert torch.equal(cache.get(STYLE, key_half)["film"], direct.float())

    def no_fit(*args, **kwargs):
        raise AssertionError("refitted a reference whose whole fit is cached")

    monkeypatch.setattr(gen, "reference_film_tables", no_fit)  # a spy: any fit now fails the test
    key_quarter, computed = precompute_style(bundle, "h", "ref", features, quarter, cache)
    assert computed and key_quarter not in (key_half,)
    film_q, film_w = cache.get(STYLE, key_quarter)["film"], cache.get(STYLE, sampler_style_key("h", features, whole))["film"]
    assert torch.equal(film_q[:1], film_w[:1]) and not torch.equal(film_q[1:], film_w[1:])
    assert precompute_style(bundle, "h", "ref", features, whole, cache)[1] is False


def test_validate_checks_the_runs_cache_entries(tmp_path):
    from typer.testing import CliRunner

    from hyperlora_core.cli import _register, app
    from hyperlora_core.shards import build_shard_table, shard_url, write_table_atomic

    _register()
    out = tmp_path / "run"
    row = {"clip_id": 1, "name": "clip_1", "job": "augment", "prompt_id": "p", "prompt": "a person waves",
           "style_id": None, "style_label": None, "variant": 0, "seed": 1, "length": 8, "fps": 20.0,
           "style_embedding": None, "generated_style_embedding": np.ones(8, np.float32),
           "joints": np.zeros((8, 22, 3), np.float32), "sampler": "{}", "model_hash": "h"}
    from schemas.clip_shard import METRIC_COLUMNS

    row.update({m: 0.5 for m in METRIC_COLUMNS})
    row["style_similarity"] = None
    write_table_atomic(build_shard_table([row]), shard_url(str(out), 0))
    (out / "plan.json").write_text('{"planned": 1, "shards": 1}')
    cache = TensorCache(str(out / "cache"))
    cache.put(TEXT, "a", _entry())
    url = cache.put(TEXT, "b", _entry())
    ok = CliRunner().invoke(app, ["validate", str(out)])
    assert ok.exit_code == 0 and "cache: 2 entries, 0 damaged" in ok.output, ok.output
    data = bytearray(open(url, "rb").read())
    data[-4] ^= 0x10
    open(url, "wb").write(bytes(data))
    bad = CliRunner().invoke(app, ["validate", str(out)])
    assert bad.exit_code == 1 and "cache: 2 entries, 1 damaged, 0 from an older version" in bad.output and "b.safetensors: damaged" in bad.output


def test_under_the_gate_a_trained_styles_reference_is_cached_with_the_hypernetworks_tables_and_says_so(
        tmp_path, monkeypatch):
    import dataclasses
    import importlib

    gen = importlib.import_module("hyperlora_core.diffusion.generate")
    from hyperlora_core.diffusion.config import SamplerConfig
    from hyperlora_core.models.prototypes import StylePrototypes
    from hyperlora_core.pipeline.cache import _metadata
    from hyperlora_core.pipeline.precompute import load_bundle, precompute_style

    bundle = load_bundle("embedded")
    inside, outside = (np.random.default_rng(s).normal(size=(48, 263)).astype(np.float32) for s in (3, 4))
    emb = gen.encode_style_refs(bundle, [inside, outside])
    unit = emb / emb.norm(dim=1, keepdim=True)
    gap = float(unit[0] @ unit[1])
    assert gap < 0.999  # the two references point apart, so a threshold between them separates them
    protos = StylePrototypes(("Trained",), unit[:1].float(), (1.0 + gap) / 2, 0.05)
    monkeypatch.setattr(bundle, "style_prototypes", protos, raising=False)
    plain = SamplerConfig(steps=3)
    gated = dataclasses.replace(plain, reference_fit_steps=3, reference_fit_batch=1, reference_fit_gate=True)
    cache = TensorCache(str(tmp_path))
    k_in, _ = precompute_style(bundle, "h", "in", inside, gated, cache)
    k_out, _ = precompute_style(bundle, "h", "out", outside, gated, cache)
    k_plain, _ = precompute_style(bundle, "h", "in", inside, plain, cache)
    assert torch.equal(cache.get(STYLE, k_in)["film"], cache.get(STYLE, k_plain)["film"])
    assert _metadata(open(cache.url(STYLE, k_in), "rb").read())["reference_fit_gate"] == "f_psi"
    assert _metadata(open(cache.url(STYLE, k_out), "rb").read())["reference_fit_gate"] == "fitted"
