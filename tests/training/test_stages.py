"""The three training stages on a tiny corpus and tiny models: they learn, freeze what they must, resume."""
from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from hyperlora_core.data import Style100
from hyperlora_core.data.corpus.mixtures import plan_blends
from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.training.data import ContentSet
from hyperlora_core.training.recipe import EMBEDDED, Recipe, run_recipe
from hyperlora_core.training.stages import (AdapterTrainConfig, DenoiserTrainConfig, VAETrainConfig, latent_statistics,
                                            TimestepSampling, diffusion_inputs, train_denoiser, train_vae)

from .conftest import TINY
from .conftest import loop_config as _loop
from .conftest import snapshot as _snapshot

def test_vae_reconstruction_improves(data, bundle, tmp_path):
    content, styles = data
    cfg = VAETrainConfig(loop=_loop(24, lr=3e-3), batch_size=8)
    state = train_vae(bundle.vae, content, styles, cfg, tmp_path / "vae", log=lambda _: None)
    first, last = state.losses[0], state.losses[-1]
    assert last["loss"] < first["loss"]
    assert set(first) >= {"rec", "joint_m", "kl"}


def test_denoiser_stage_trains_only_the_denoiser(data, bundle, tmp_path):
    content, styles = data
    vae_before = _snapshot(bundle.vae)
    den_before = _snapshot(bundle.denoiser)
    train_denoiser(bundle.denoiser, bundle.vae, bundle.text_encoder, content, styles,
                   DenoiserTrainConfig(loop=_loop(3), batch_size=6), tmp_path / "den", log=lambda _: None)
    assert all(torch.equal(v, bundle.vae.state_dict()[k]) for k, v in vae_before.items())
    assert any(not torch.equal(v, bundle.denoiser.state_dict()[k]) for k, v in den_before.items())


def test_a_training_draw_targets_what_the_schedule_says_the_network_predicts():
    """Same rng, same t and z_t; the target is v for SALAD's parameterisation and the clean latent for
    "sample", and each is the other's under the schedule's conversion."""
    import numpy as np

    from hyperlora_core.diffusion.schedule import DDIMSchedule

    z0 = torch.randn(5, 6, 7, 8, generator=torch.Generator().manual_seed(0))
    v_sch, x_sch = DDIMSchedule(zero_terminal_snr=True), DDIMSchedule(zero_terminal_snr=True, prediction_type="sample")
    t, z_t, v = diffusion_inputs(v_sch, z0, np.random.default_rng(3))
    t2, z_t2, x = diffusion_inputs(x_sch, z0, np.random.default_rng(3))
    assert torch.equal(t, t2) and torch.equal(z_t, z_t2) and torch.equal(x, z0)
    assert len(set(t.tolist())) > 1 and 0 <= int(t.min()) and int(t.max()) < 1000
    assert torch.allclose(x_sch.output_to_v(z_t, x, t), v, atol=1e-4)
    noise = (z_t - v_sch.alpha_bar(t).sqrt().float()[:, None, None, None] * z0) / (
        1 - v_sch.alpha_bar(t)).sqrt().float()[:, None, None, None]
    assert torch.allclose(v, v_sch.v_target(z0, noise, t), atol=1e-4)


def test_logit_normal_timesteps_crowd_the_middle_noise_levels_and_shift_with_their_mean():
    import numpy as np

    from hyperlora_core.diffusion.schedule import DDIMSchedule

    sch, z0 = DDIMSchedule(), torch.zeros(4000, 1, 1, 1)

    def draw(sampling):
        return diffusion_inputs(sch, z0, np.random.default_rng(0), sampling)[0].numpy()

    uniform, middle = draw(None), draw(TimestepSampling(kind="logit_normal"))
    assert np.array_equal(uniform, draw(TimestepSampling()))  # "uniform" is the default draw, unchanged
    inside = lambda t: float(((t >= 269) & (t <= 730)).mean())  # noqa: E731  (sigmoid(±1) of 999)
    assert inside(uniform) == pytest.approx(0.46, abs=0.03) and inside(middle) == pytest.approx(0.683, abs=0.03)
    assert 0 <= middle.min() and middle.max() <= 999
    high = draw(TimestepSampling(kind="logit_normal", logit_mean=1.0))
    assert np.median(high) == pytest.approx(999 / (1 + np.exp(-1.0)), abs=15)
    with pytest.raises(ValueError, match="expected 'uniform' or 'logit_normal', found 'cosine'"):
        TimestepSampling(kind="cosine")
    with pytest.raises(ValueError, match="logit_std: expected > 0, found 0.0"):
        TimestepSampling(kind="logit_normal", logit_std=0.0)


def _tiny_recipe() -> Recipe:
    """The embedded recipe at TINY's sizes, two steps per stage."""
    return dataclasses.replace(
        EMBEDDED, name="tiny", model=TINY,
        vae=VAETrainConfig(loop=_loop(2), batch_size=4),
        denoiser=DenoiserTrainConfig(loop=_loop(2), batch_size=4),
        adapter=AdapterTrainConfig(loop=_loop(2), n_styles=3, per_style=2),
    )


def test_a_recipe_run_resumes_and_yields_a_loadable_bundle(tiny_corpus, tmp_path):
    recipe = _tiny_recipe()
    assert isinstance(recipe, Recipe)
    bundle, history = run_recipe(recipe, tiny_corpus, tmp_path / "runs", log=lambda _: None)
    assert [history[k][-1]["step"] for k in ("vae", "denoiser", "adapter")] == [2, 2, 2]
    lines = []
    again, _ = run_recipe(recipe, tiny_corpus, tmp_path / "runs", log=lines.append)
    assert sum("nothing to do" in line for line in lines) == 3
    assert again.content_hash() == bundle.content_hash()
    bundle.save(tmp_path / "bundle")
    assert ModelBundle.load(tmp_path / "bundle").content_hash() == bundle.content_hash()


def test_a_trained_bundle_carries_the_prototypes_of_exactly_the_styles_its_adapter_trained_on(tiny_corpus, tmp_path):
    held = ("LeanLeft", "Crouched")
    recipe = dataclasses.replace(_tiny_recipe(), hold_out=held)
    lines = []
    bundle, _ = run_recipe(recipe, tiny_corpus, tmp_path / "runs", log=lines.append)
    protos = bundle.style_prototypes
    ds = Style100(tiny_corpus / "100style")
    trained = set(ds.styles()) - set(ds.unseen_styles()) - set(held)
    assert set(protos.names) == {s for s in trained if sum(c.style == s for c in ds) >= 2}
    assert -1.0 <= protos.threshold <= 1.0 and protos.quantile == 0.05
    assert any(line.startswith("style prototypes:") for line in lines)
    bundle.save(tmp_path / "bundle")
    assert ModelBundle.load(tmp_path / "bundle").style_prototypes.names == protos.names


def test_a_recipe_can_keep_another_bundles_vae_and_refuses_one_trained_for_something_else(tiny_corpus, tmp_path):
    recipe = _tiny_recipe()
    source, _ = run_recipe(recipe, tiny_corpus, tmp_path / "first", log=lambda _: None)
    lines = []
    bundle, history = run_recipe(recipe, tiny_corpus, tmp_path / "second", log=lines.append, vae_from=source)
    assert history["vae_from"] == source.content_hash() and history["vae"] == []
    assert not (tmp_path / "second" / "vae").exists()  # the VAE stage never ran
    assert any(f"taken from bundle {source.content_hash()[:8]}" in line for line in lines)
    assert all(torch.equal(v, source.vae.state_dict()[k]) for k, v in bundle.vae.state_dict().items())
    assert history["denoiser"][-1]["step"] == 2
    other = ModelBundle.create(TINY.replace(vae=TINY.vae.replace(dropout=0.1)), seed=0, mean=source.mean, std=source.std)
    with pytest.raises(InputError, match="the bundle's VAE is not the recipe's"):
        run_recipe(recipe, tiny_corpus, tmp_path / "third", log=lambda _: None, vae_from=other)
    shifted = ModelBundle.create(TINY, seed=0, mean=source.mean + 0.5, std=source.std)
    with pytest.raises(InputError, match="other feature statistics.*max difference 0.5"):
        run_recipe(recipe, tiny_corpus, tmp_path / "third", log=lambda _: None, vae_from=shifted)


def test_a_recipe_that_standardises_latents_trains_the_denoiser_on_unit_channels_and_ships_the_statistics(
        tiny_corpus, tmp_path):
    recipe = dataclasses.replace(
        EMBEDDED, name="tiny-std", model=TINY, standardise_latents=True,
        vae=VAETrainConfig(loop=_loop(2), batch_size=4),
        denoiser=DenoiserTrainConfig(loop=_loop(1), batch_size=4),
        adapter=AdapterTrainConfig(loop=_loop(1), n_styles=3, per_style=2),
    )
    lines: list[str] = []
    bundle, _ = run_recipe(recipe, tiny_corpus, tmp_path / "runs", log=lines.append)
    assert bundle.vae.standardises_latents and any("latents standardised" in line for line in lines)
    content = ContentSet(tiny_corpus / "humanml3d", split="train")
    mean, std = latent_statistics(bundle.vae, content)  # measured again through the standardising VAE
    torch.testing.assert_close(mean, torch.zeros_like(mean), atol=1e-4, rtol=0)
    torch.testing.assert_close(std, torch.ones_like(std), atol=1e-4, rtol=0)
    # the statistics are a function of the VAE and the data: a resumed run finds the same ones
    again, _ = run_recipe(recipe, tiny_corpus, tmp_path / "runs", log=lambda _: None)
    assert torch.equal(again.vae.latent_std, bundle.vae.latent_std) and again.content_hash() == bundle.content_hash()
    h = bundle.save(tmp_path / "bundle")
    assert ModelBundle.load(tmp_path / "bundle").content_hash() == h
    assert not EMBEDDED.standardise_latents  # the shipped recipe does not (docs/fidelity.md)


def test_scaled_recipes_keep_everything_but_the_step_counts():
    quick = EMBEDDED.scaled(0.01)
    assert quick.denoiser.loop.steps == round(EMBEDDED.denoiser.loop.steps * 0.01)
    assert quick.model == EMBEDDED.model and quick.adapter.n_styles == EMBEDDED.adapter.n_styles


def test_vae_joint_losses_separate_root_drift_from_pose_and_see_feet_on_the_floor():
    import torch

    from hyperlora_core.training.stages import joint_losses

    g = torch.Generator().manual_seed(0)
    target = torch.rand((2, 10, 22, 3), generator=g) + torch.tensor([0.0, 0.1, 0.0])
    mask = torch.ones((2, 10), dtype=torch.bool)
    drifted = target + torch.tensor([0.5, 0.0, 0.0])  # the whole body shifted: trajectory error only
    rel, glob, foot = joint_losses(drifted, target, mask)
    assert rel.item() < 1e-6 and abs(glob.item() - 0.5) < 1e-5 and foot.item() < 1e-6
    pressed = target.clone()
    pressed[:, :, [7, 8, 10, 11], 1] = 0.0  # ankles and toes flattened onto the floor
    rel, glob, foot = joint_losses(pressed, target, mask)
    heights = target[:, :, [7, 8, 10, 11], 1].mean().item()
    assert foot.item() >= heights - 1e-5 and rel.item() > 0
    half = mask.clone()
    half[:, 5:] = False  # padded frames never count
    assert joint_losses(pressed, target, half)[2].item() < 10.0


def test_root_height_and_posture_terms_see_what_per_frame_terms_average_away():
    import numpy as np

    from hyperlora_core.training.stages import ROOT_HEIGHT, posture_error, root_height_error

    std = np.ones(263, np.float32)
    std[ROOT_HEIGHT] = 0.05
    x = torch.zeros(2, 8, 263)
    mask = torch.ones(2, 8, dtype=torch.bool)
    low = x.clone()
    low[..., ROOT_HEIGHT] -= 3.0  # 3 σ lower: 0.15 m
    assert root_height_error(low, x, mask, std).item() == pytest.approx(0.15)
    mask[:, 4:] = False
    low[:, 4:, ROOT_HEIGHT] = 100.0  # padding never counts
    assert root_height_error(low, x, mask, std).item() == pytest.approx(0.15)

    g = torch.Generator().manual_seed(0)
    target = torch.rand((2, 10, 22, 3), generator=g)
    full = torch.ones((2, 10), dtype=torch.bool)
    assert posture_error(target + torch.tensor([2.0, 0.0, 0.0]), target, full).item() < 1e-6  # drift is no posture
    leaned = target.clone()
    leaned[:, :, 12, 0] += 0.22  # the neck held 0.22 m to the side for the whole clip
    assert posture_error(leaned, target, full).item() == pytest.approx(0.22 / 22, rel=1e-4)
    wobble = target.clone()
    wobble[:, ::2, 12, 0] += 0.22  # the same offset alternating frame to frame mostly cancels in the clip mean
    wobble[:, 1::2, 12, 0] -= 0.22
    assert posture_error(wobble, target, full).item() < 1e-6


def test_the_embedded_recipe_keeps_style_out_of_the_backbone_and_the_noise():
    # docs/fidelity.md: zero terminal SNR, content-only denoiser, style-heavy VAE with height/posture terms
    assert EMBEDDED.model.diffusion.zero_terminal_snr
    assert EMBEDDED.denoiser.style_share == 0.0
    assert EMBEDDED.vae.style_share >= 0.5 and EMBEDDED.vae.root_height_weight > 0 and EMBEDDED.vae.posture_weight > 0


def test_the_shipped_recipe_is_the_previous_one_with_rotary_temporal_attention_still_predicting_v():
    """Bundle 3f963698 (docs/fidelity.md): "embedded-v5" (2c3fa779) plus DenoiserConfig.temporal_rope, nothing else."""
    from hyperlora_core.training.recipe import RECIPES

    v5 = RECIPES["embedded-v5"]
    assert EMBEDDED.model.denoiser.temporal_rope and EMBEDDED.model.diffusion.prediction_type == "v_prediction"
    assert not v5.model.denoiser.temporal_rope and v5.model == ModelConfig.embedded()
    assert EMBEDDED.model.replace(denoiser=v5.model.denoiser) == v5.model
    assert dataclasses.replace(EMBEDDED, name=v5.name, model=v5.model) == v5
    # the ablation of the shipped recipe is on the shipped backbone, so --backbone-from accepts that bundle
    nosupcon = RECIPES["embedded-nosupcon"]
    assert nosupcon.model == EMBEDDED.model and not nosupcon.adapter.supcon


def test_the_rope_candidate_is_the_previous_recipe_on_an_x0_rotary_backbone():
    from hyperlora_core.training.recipe import RECIPES

    v5 = RECIPES["embedded-v5"]
    rope = RECIPES["embedded-rope"]
    assert rope.model.denoiser.temporal_rope and rope.model.diffusion.prediction_type == "sample"
    assert rope.model.replace(denoiser=v5.model.denoiser, diffusion=v5.model.diffusion) == v5.model
    assert (rope.vae, rope.denoiser, rope.adapter) == (v5.vae, v5.denoiser, v5.adapter)
    short = RECIPES["embedded-x0-rope"]
    assert short.model == rope.model and short.denoiser == RECIPES["embedded-x0"].denoiser
    # the adapter experiments were run on 2c3fa779's backbone and keep its model
    for name in ("embedded-contents", "embedded-prior", "embedded-foot", "embedded-latnorm", "embedded-v4"):
        assert RECIPES[name].model == v5.model, name


def test_style_contents_reach_the_adapter_stage_only_and_leave_other_recipes_as_they_were(tiny_corpus, tmp_path):
    """A recipe with style_contents writes that folder into its run and trains the adapter on both style folders;
    the backbone trains exactly as without it, and recipes without it keep their recipe.json."""
    from hyperlora_core.training.recipe import RECIPES

    assert "style_contents" not in EMBEDDED.to_dict() and EMBEDDED.style_contents == 0
    contents = RECIPES["embedded-contents"]
    assert contents.to_dict()["style_contents"] == 10
    v5 = RECIPES["embedded-v5"]
    assert dataclasses.replace(contents, name=v5.name, style_contents=0) == v5
    plain = _tiny_recipe()
    with_contents = dataclasses.replace(plain, style_contents=2)
    lines = []
    a, _ = run_recipe(plain, tiny_corpus, tmp_path / "plain", log=lambda _: None)
    b, _ = run_recipe(with_contents, tiny_corpus, tmp_path / "contents", log=lines.append)
    assert (tmp_path / "contents" / "style_contents" / "style_contents.json").is_file()
    assert not (tmp_path / "plain" / "style_contents").exists()
    assert any("+ 2 clips per seen style on other content" in line for line in lines)
    for module in ("vae", "denoiser"):
        sa, sb = getattr(a, module).state_dict(), getattr(b, module).state_dict()
        assert all(torch.equal(v, sb[k]) for k, v in sa.items())
    sa, sb = a.hyperlora.state_dict(), b.hyperlora.state_dict()
    assert any(not torch.equal(v, sb[k]) for k, v in sa.items())


def test_style_mixtures_add_blended_styles_to_the_adapters_data_and_are_recorded_in_the_recipe(tiny_corpus, tmp_path):
    """A recipe with style_mixtures writes the blends into its run and trains the adapter on them beside the seen
    styles: the same backbone and seed give another adapter than without them. Held-out styles stay out of both."""
    from hyperlora_core.data.corpus.styles import VALIDATION_STYLES
    from hyperlora_core.training.recipe import RECIPES

    val, mix_val = RECIPES["embedded-val"], RECIPES["embedded-mix-val"]
    assert val.hold_out == mix_val.hold_out == VALIDATION_STYLES and val.to_dict()["hold_out"] == list(VALIDATION_STYLES)
    assert dataclasses.replace(val, name="embedded", hold_out=()) == EMBEDDED and "hold_out" not in EMBEDDED.to_dict()
    assert dataclasses.replace(mix_val, name="embedded-mix", hold_out=()) == RECIPES["embedded-mix"]
    mix_nosup, mix_nosup_val = RECIPES["embedded-mix-nosupcon"], RECIPES["embedded-mix-nosupcon-val"]
    assert not mix_nosup.adapter.supcon and mix_nosup_val.hold_out == VALIDATION_STYLES
    assert dataclasses.replace(mix_nosup, name="embedded-mix", adapter=RECIPES["embedded-mix"].adapter) == RECIPES["embedded-mix"]
    assert dataclasses.replace(mix_nosup_val, name="embedded-mix-nosupcon", hold_out=()) == mix_nosup

    assert "style_mixtures" not in EMBEDDED.to_dict() and EMBEDDED.style_mixtures == 0
    mix = RECIPES["embedded-mix"]
    assert (mix.to_dict()["style_mixtures"], mix.to_dict()["mixture_clips"], mix.adapter.loop.steps) == (30, 12, 1500)
    assert dataclasses.replace(mix, name="embedded", style_mixtures=0, adapter=EMBEDDED.adapter) == EMBEDDED
    plain = _tiny_recipe()
    backbone, _ = run_recipe(plain, tiny_corpus, tmp_path / "backbone", log=lambda _: None)
    lines = []
    a, _ = run_recipe(plain, tiny_corpus, tmp_path / "plain", log=lambda _: None, backbone_from=backbone)
    held = ("Stiff", "LimpLeft", "ArmsAboveHead", "LeanLeft", "March")  # plan_blends(2)'s parents and more
    assert {p for blend in plan_blends(2) for p in blend.parents} <= set(held)
    b, _ = run_recipe(dataclasses.replace(plain, style_mixtures=2, mixture_clips=2, hold_out=held), tiny_corpus,
                      tmp_path / "mix", log=lines.append, backbone_from=backbone)
    recipe = json.loads((tmp_path / "mix" / "recipe.json").read_text())
    assert recipe["style_mixtures"] == 2 and recipe["hold_out"] == list(held)
    folder = tmp_path / "mix" / "style_mixtures"
    blends = json.loads((folder / "mixtures.json").read_text())["blends"]
    assert Style100(folder).styles() == [blend["name"] for blend in blends] and len(Style100(folder)) == 4
    assert not {p for blend in blends for p in blend["parents"]} & set(held)  # the held-out styles blend with nothing
    kept_out = next(line for line in lines if line.startswith("data:"))
    assert all(style in kept_out for style in held)
    assert any("+ 2 blends of two seen styles, 2 clips each" in line for line in lines)
    sa, sb = a.hyperlora.state_dict(), b.hyperlora.state_dict()
    assert any(not torch.equal(v, sb[k]) for k, v in sa.items())


def test_a_recipe_can_take_another_bundles_backbone_and_train_the_adapter_alone(tiny_corpus, tmp_path):
    recipe = _tiny_recipe()
    source, _ = run_recipe(recipe, tiny_corpus, tmp_path / "first", log=lambda _: None)
    lines = []
    bundle, history = run_recipe(recipe, tiny_corpus, tmp_path / "second", log=lines.append, backbone_from=source)
    assert history["backbone_from"] == history["vae_from"] == source.content_hash()
    assert history["vae"] == [] and history["denoiser"] == [] and history["adapter"][-1]["step"] == 2
    assert not (tmp_path / "second" / "vae").exists() and not (tmp_path / "second" / "denoiser").exists()
    assert f"[denoiser] taken from bundle {source.content_hash()[:8]}; not trained" in lines
    for part in ("vae", "denoiser"):
        theirs = getattr(source, part).state_dict()
        assert all(torch.equal(v, theirs[k]) for k, v in getattr(bundle, part).state_dict().items())
    wider = ModelBundle.create(TINY.replace(denoiser=TINY.denoiser.replace(ff_dim=48)), seed=0, mean=source.mean,
                               std=source.std)
    with pytest.raises(InputError, match="the bundle's denoiser is not the recipe's") as err:
        run_recipe(recipe, tiny_corpus, tmp_path / "third", log=lambda _: None, backbone_from=wider)
    assert err.value.field == "config.denoiser" and "'ff_dim': 48" in err.value.found
    with pytest.raises(InputError, match="give the VAE's source once"):
        run_recipe(recipe, tiny_corpus, tmp_path / "third", log=lambda _: None, vae_from=source, backbone_from=source)
    assert not (tmp_path / "third").exists() or not any((tmp_path / "third").glob("*/last"))
