"""The adapter stage: it trains f_θ and f_ψ with the backbone frozen, with SupCon or without, and its options
(prior preservation, embedding noise) change its draws only when they are on."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from hyperlora_core.training.stages import AdapterTrainConfig, train_adapter

from .conftest import loop_config as _loop
from .conftest import snapshot as _snapshot


@pytest.mark.parametrize("supcon", [True, False])
def test_adapter_stage_keeps_the_backbone_frozen(data, bundle, tmp_path, supcon):
    _, styles = data
    frozen = {name: _snapshot(m) for name, m in (("vae", bundle.vae), ("denoiser", bundle.denoiser))}
    hyper_before = _snapshot(bundle.hyperlora)
    cfg = AdapterTrainConfig(loop=_loop(3), n_styles=4, per_style=2, supcon=supcon)
    state = train_adapter(bundle.style_encoder, bundle.hyperlora, bundle.denoiser, bundle.vae, bundle.text_encoder,
                          styles, cfg, tmp_path / f"adapter{supcon}", log=lambda _: None)
    for name, module in (("vae", bundle.vae), ("denoiser", bundle.denoiser)):
        assert all(torch.equal(v, module.state_dict()[k]) for k, v in frozen[name].items()), name
    assert any(not torch.equal(v, bundle.hyperlora.state_dict()[k]) for k, v in hyper_before.items())
    assert ("supcon" in state.losses[-1]) == supcon


def test_prior_preservation_trains_on_content_clips_and_is_off_by_default(data, bundle, tmp_path):
    """With prior_clips the adapter's loss adds the content clips' own MSE under the batch's styles (logged as
    "prior"); the default run draws no content clip, so recipes without it train exactly as before."""
    content, styles = data
    args = (bundle.style_encoder, bundle.hyperlora, bundle.denoiser, bundle.vae, bundle.text_encoder, styles)
    base = AdapterTrainConfig(loop=_loop(2), n_styles=3, per_style=2)
    with pytest.raises(ValueError, match=r"prior_clips=2 needs the content clips \(content=None\)"):
        train_adapter(*args, dataclasses.replace(base, prior_clips=2), tmp_path / "refused", log=lambda _: None)
    start = [{k: v.clone() for k, v in m.state_dict().items()} for m in (bundle.hyperlora, bundle.style_encoder)]
    runs = {}
    for name, cfg in (("off", base), ("off_with_content", base), ("on", dataclasses.replace(base, prior_clips=2))):
        bundle.hyperlora.load_state_dict(start[0])
        bundle.style_encoder.load_state_dict(start[1])
        state = train_adapter(*args, cfg, tmp_path / name, log=lambda _: None,
                              content=None if name == "off" else content)
        runs[name] = (state.losses[-1], {k: v.clone() for k, v in bundle.hyperlora.state_dict().items()})
    assert "prior" in runs["on"][0] and runs["on"][0]["prior"] > 0
    assert "prior" not in runs["off"][0]
    same = all(torch.equal(v, runs["off_with_content"][1][k]) for k, v in runs["off"][1].items())
    assert same  # content given but prior off: not one extra draw
    assert any(not torch.equal(v, runs["on"][1][k]) for k, v in runs["off"][1].items())


def test_style_noise_feeds_the_hypernetwork_a_noised_unit_embedding_and_supcon_the_clean_one(data, bundle, tmp_path):
    """With style_noise f_ψ reads normalize(s + σε), a unit vector other than s, drawn from the run's own generator
    (two runs agree bit for bit); without it f_ψ reads s itself. A negative σ is refused naming the field."""
    _, styles = data
    args = (bundle.style_encoder, bundle.hyperlora, bundle.denoiser, bundle.vae, bundle.text_encoder, styles)
    base = AdapterTrainConfig(loop=_loop(2), n_styles=3, per_style=2)
    assert base.style_noise == 0.0
    with pytest.raises(ValueError, match=r"^AdapterTrainConfig.style_noise: expected >= 0, found -0.1$"):
        dataclasses.replace(base, style_noise=-0.1)
    start = [{k: v.clone() for k, v in m.state_dict().items()} for m in (bundle.hyperlora, bundle.style_encoder)]
    seen = {}
    for name, sigma in (("off", 0.0), ("on", 0.3), ("on_again", 0.3)):
        bundle.hyperlora.load_state_dict(start[0])
        bundle.style_encoder.load_state_dict(start[1])
        encoded, read = [], []
        hook = bundle.style_encoder.register_forward_hook(lambda _m, _i, out: encoded.append(out.detach().clone()))
        film = bundle.hyperlora.stylized_film
        bundle.hyperlora.stylized_film = lambda s, *a, **k: (read.append(s.detach().clone()), film(s, *a, **k))[1]
        try:
            train_adapter(*args, dataclasses.replace(base, style_noise=sigma), tmp_path / name, log=lambda _: None)
        finally:
            hook.remove()
            del bundle.hyperlora.stylized_film
        seen[name] = (encoded, read)
    for clean, fed in zip(*seen["off"]):
        assert torch.equal(clean, fed)
    for clean, fed in zip(*seen["on"]):
        assert torch.allclose(fed.norm(dim=-1), torch.ones(len(fed)), atol=1e-5)
        cos = (clean * fed).sum(-1)
        assert bool((cos < 0.999).all()) and bool((cos > 0).all()), cos
    assert all(torch.equal(a, b) for a, b in zip(seen["on"][1], seen["on_again"][1]))
