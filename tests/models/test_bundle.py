"""ModelBundle: one directory with every model, the normalisation and a stable content hash."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig

CFG = ModelConfig.embedded()


def outputs(bundle: ModelBundle) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 16, 263, generator=g)
    mean, _ = bundle.vae.encode(x)
    t = torch.tensor([5, 700])
    text, tmask = torch.randn(2, 6, 384, generator=g), torch.ones(2, 6, dtype=torch.bool)
    s = bundle.style_encoder(mean)
    film = bundle.hyperlora.stylized_film(s, t, bundle.denoiser)
    v = bundle.denoiser(mean, t, text, tmask, film=film)
    return [mean, bundle.vae.decode(mean), s, v, bundle.normalize(x)]


def test_save_load_round_trip_gives_identical_outputs_and_hash(tmp_path):
    mean, std = torch.randn(263), torch.rand(263) + 0.5
    bundle = ModelBundle.create(CFG, seed=1, mean=mean, std=std).eval()
    with torch.no_grad():  # a trained adapter: B no longer zero
        for net in bundle.hyperlora.nets:
            net.head_B[-1].weight.normal_(0, 0.1)
    h = bundle.save(tmp_path / "b")
    back = ModelBundle.load(tmp_path / "b")
    assert back.config == CFG
    assert h == bundle.content_hash() == back.content_hash()
    with torch.no_grad():
        for a, b in zip(outputs(bundle), outputs(back)):
            assert torch.equal(a, b)
    torch.testing.assert_close(back.denormalize(back.normalize(mean)), mean)


def test_normalize_and_denormalize_use_the_bundle_s_own_statistics():
    mean, std = torch.linspace(-1.0, 1.0, 263), torch.linspace(0.5, 2.0, 263)
    bundle = ModelBundle.create(CFG, seed=0, mean=mean, std=std)
    x = torch.randn(2, 5, 263, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    torch.testing.assert_close(bundle.normalize(x), (x - mean.double()) / std.double())
    out = bundle.denormalize(x)
    assert out.dtype == torch.float64  # the statistics follow the features' dtype
    torch.testing.assert_close(out, x * std.double() + mean.double())
    torch.testing.assert_close(bundle.denormalize(bundle.normalize(x)), x)


def test_the_hash_is_deterministic_and_tracks_every_part(tmp_path):
    a = ModelBundle.create(CFG, seed=3)
    assert a.content_hash() == ModelBundle.create(CFG, seed=3).content_hash()
    assert a.content_hash() != ModelBundle.create(CFG, seed=4).content_hash()
    before = a.content_hash()
    a.std = a.std * 2
    assert a.content_hash() != before


def test_a_changed_file_is_refused(tmp_path):
    ModelBundle.create(CFG).save(tmp_path)
    (tmp_path / "normalization.safetensors").write_bytes(b"x")
    with pytest.raises(InputError, match="normalization"):
        ModelBundle.load(tmp_path)


def test_the_text_encoder_is_built_on_first_use_only():
    bundle = ModelBundle.create(CFG)
    sentinel = object()
    bundle.text_encoder = sentinel
    assert bundle.text_encoder is sentinel


def test_the_format_and_the_schedule_are_recorded_and_an_old_format_is_refused(tmp_path):
    import json

    ModelBundle.create(CFG, seed=0).save(tmp_path / "b")
    doc = json.loads((tmp_path / "b" / "config.json").read_text())
    assert doc["format"] == 2
    assert doc["config"]["diffusion"] == {"num_train_steps": 1000, "beta_start": 0.00085, "beta_end": 0.012,
                                          "zero_terminal_snr": True}
    doc["format"] = 1
    (tmp_path / "b" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        ModelBundle.load(tmp_path / "b")
    assert err.value.field == "format" and "timestep embedding" in str(err.value) and "config.json" in str(err.value)


def test_latent_statistics_travel_with_the_bundle_and_only_change_its_hash_when_set(tmp_path):
    plain = ModelBundle.create(CFG, seed=1)
    before = plain.content_hash()
    plain.save(tmp_path / "plain")
    from safetensors.torch import load_file

    assert set(load_file(str(tmp_path / "plain" / "normalization.safetensors"))) == {"mean", "std"}
    g = torch.Generator().manual_seed(0)
    mean, std = torch.randn(7, 16, generator=g), torch.rand(7, 16, generator=g) + 0.5
    plain.vae.set_latent_stats(mean, std)
    assert plain.content_hash() != before
    h = plain.save(tmp_path / "std")
    back = ModelBundle.load(tmp_path / "std")
    assert back.content_hash() == h and torch.equal(back.vae.latent_mean, mean) and torch.equal(back.vae.latent_std, std)
    with torch.no_grad():
        for a, b in zip(outputs(plain.eval()), outputs(back.eval())):
            assert torch.equal(a, b)


def test_a_bundle_with_half_its_latent_statistics_is_refused(tmp_path):
    from safetensors.torch import save_file

    from hyperlora_core.models.tensor_file import file_sha256

    bundle = ModelBundle.create(CFG, seed=1)
    bundle.save(tmp_path)
    stats = tmp_path / "normalization.safetensors"
    save_file({"mean": bundle.mean, "std": bundle.std, "latent_mean": torch.zeros(7, 16)}, str(stats))
    cfg = tmp_path / "config.json"
    import json

    doc = json.loads(cfg.read_text())
    doc["hashes"]["normalization"] = file_sha256(stats)
    cfg.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="latent statistics are incomplete"):
        ModelBundle.load(tmp_path)
