"""The reference-fit gate (SamplerConfig.reference_fit_gate): a reference inside a trained style keeps f_ψ's tables
and is never fitted; one outside is fitted exactly as without the gate; a bundle without prototypes is refused."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import hyperlora_core.diffusion.reference_fit as reference_fit
from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import encode_style_refs, fitted_references, make_sampler, style_film_tables
from hyperlora_core.errors import InputError
from hyperlora_core.models.prototypes import StylePrototypes
from hyperlora_core.pipeline.cache import sampler_style_key

FIT = SamplerConfig(steps=4, reference_fit_steps=10, reference_fit_lr=1e-2, reference_fit_batch=2)
GATED = dataclasses.replace(FIT, reference_fit_gate=True)


def _prototypes_around(emb: torch.Tensor, inside: int) -> StylePrototypes:
    """Prototypes whose only style sits exactly on reference ``inside``'s embedding, with the threshold just under
    it, so that reference is inside and (for these embeddings, checked) the others are not."""
    unit = emb[inside] / emb[inside].norm()
    cos = (emb / emb.norm(dim=1, keepdim=True)) @ unit
    others = torch.cat([cos[:inside], cos[inside + 1:]])
    threshold = float((1.0 + float(others.max())) / 2)
    assert float(others.max()) < threshold < 1.0
    return StylePrototypes(("Trained",), unit[None].float(), threshold, 0.05)


def test_inside_keeps_the_hypernetworks_tables_and_outside_is_fitted_as_without_the_gate(tiny_bundle, monkeypatch):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips[:3]
    emb = encode_style_refs(bundle, clips)
    monkeypatch.setattr(bundle, "style_prototypes", _prototypes_around(emb, inside=1), raising=False)
    fits = []
    real_fit = reference_fit.fit_reference_factors
    monkeypatch.setattr(reference_fit, "fit_reference_factors",
                        lambda b, s, z, e, text="": fits.append(z.shape) or real_fit(b, s, z, e, text))
    assert fitted_references(bundle, GATED, emb).tolist() == [True, False, True]
    gated = style_film_tables(bundle, make_sampler(bundle, GATED), clips, emb)
    assert len(fits) == 2  # the inside reference was not fitted at all
    plain = make_sampler(bundle, FIT).film_tables(emb)
    assert torch.equal(gated[1], plain[1])
    fits.clear()
    ungated = style_film_tables(bundle, make_sampler(bundle, FIT), clips, emb)
    assert len(fits) == 3
    assert torch.allclose(gated[[0, 2]], ungated[[0, 2]], atol=1e-5)
    assert not torch.allclose(gated[0], plain[0])


def test_every_reference_inside_means_no_fit_at_all(tiny_bundle, monkeypatch):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips[:2]
    emb = encode_style_refs(bundle, clips)
    loose = StylePrototypes(("Trained",), (emb[0] / emb[0].norm())[None].float(), -1.0, 0.05)
    monkeypatch.setattr(bundle, "style_prototypes", loose, raising=False)
    monkeypatch.setattr(reference_fit, "fit_reference_factors", lambda *a, **k: pytest.fail("fitted"))
    sampler = make_sampler(bundle, GATED)
    assert torch.equal(style_film_tables(bundle, sampler, clips, emb), sampler.film_tables(emb))


def test_without_the_gate_or_the_fit_the_prototypes_are_not_read(tiny_bundle, monkeypatch):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips[:2]
    emb = encode_style_refs(bundle, clips)
    monkeypatch.setattr(bundle, "style_prototypes", None, raising=False)
    assert fitted_references(bundle, FIT, emb).all()
    assert not fitted_references(bundle, dataclasses.replace(GATED, reference_fit_steps=0), emb).any()


def test_a_bundle_without_prototypes_is_refused_naming_the_setting(tiny_bundle, monkeypatch):
    bundle, clips = tiny_bundle.bundle, tiny_bundle.clips[:1]
    monkeypatch.setattr(bundle, "style_prototypes", None, raising=False)
    with pytest.raises(InputError, match="style prototypes") as exc:
        style_film_tables(bundle, make_sampler(bundle, GATED), clips, encode_style_refs(bundle, clips))
    assert "reference_fit_gate" in str(exc.value) and "--prototypes-only" in str(exc.value)


def test_the_gate_joins_the_cache_key_and_the_written_config_only_when_set():
    feats = np.random.default_rng(0).standard_normal((40, 263)).astype(np.float32)
    assert sampler_style_key("h", feats, GATED) != sampler_style_key("h", feats, FIT)
    assert sampler_style_key("h", feats, dataclasses.replace(GATED, reference_fit_gate=False)) == \
        sampler_style_key("h", feats, FIT)
    assert "reference_fit_gate" not in FIT.to_dict()
    assert GATED.to_dict()["reference_fit_gate"] is True
    assert SamplerConfig.from_dict(GATED.to_dict()) == GATED


@pytest.mark.parametrize("value", [1, "yes", None])
def test_a_gate_that_is_not_a_bool_is_refused(value):
    with pytest.raises(ValueError, match="SamplerConfig.reference_fit_gate"):
        SamplerConfig(reference_fit_gate=value)


def test_a_references_embedding_and_so_its_gate_decision_do_not_depend_on_its_neighbours():
    """The gate decides on f_θ's embedding, so that embedding must be the reference's own: the shipped bundle's
    references of mixed and equal lengths, encoded together, in pairs and alone, give the same bits."""
    from hyperlora_core.weights import load_embedded_bundle

    bundle = load_embedded_bundle()
    rng = np.random.default_rng(0)
    refs = [rng.normal(size=(n, 263)).astype(np.float32) * 0.1 for n in (196, 120, 96, 196, 88, 196)]
    refs = [r + np.asarray(bundle.mean, dtype=np.float32) for r in refs]  # denormalised around the data mean
    alone = torch.cat([encode_style_refs(bundle, [r]) for r in refs])
    assert torch.equal(encode_style_refs(bundle, refs), alone)
    assert torch.equal(torch.cat([encode_style_refs(bundle, refs[i:i + 2]) for i in (0, 2, 4)]), alone)
    gated = dataclasses.replace(GATED, steps=20)
    decisions = fitted_references(bundle, gated, alone).tolist()
    assert fitted_references(bundle, gated, encode_style_refs(bundle, refs)).tolist() == decisions
