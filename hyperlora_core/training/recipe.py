"""Training recipes: the sizes, step counts and data of a full backbone + adapter run.

``EMBEDDED`` is the recipe behind the weights that ship with the project; ``jobs/train.py --recipe
embedded`` reruns it from the embedded corpus and resumes from the last checkpoint of each stage.
Unseen styles (``unseen_styles.txt``) are kept out of every stage, so the unseen-style experiments of
the evaluation stay honest.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..data import Style100
from ..data.corpus.mixtures import Blend, plan_blends, write_style_mixtures
from ..data.corpus.style_contents import seen_styles, write_style_contents
from ..data.corpus.styles import VALIDATION_STYLES
from ..diffusion.schedule import DDIMSchedule
from ..errors import InputError
from ..fileio import write_text
from ..models.bundle import ModelBundle
from ..models.config import DiffusionConfig, ModelConfig
from .data import ContentSet, StyleSet
from .prototypes import training_style_prototypes
from .loop import LoopConfig
from .state import TrainState
from .stages import (AdapterTrainConfig, DenoiserTrainConfig, TimestepSampling, VAETrainConfig, latent_statistics,
                     train_adapter, train_denoiser, train_vae)


VAE_STEPS = 3000


@dataclass(frozen=True)
class Recipe:
    name: str
    model: ModelConfig
    vae: VAETrainConfig
    denoiser: DenoiserTrainConfig
    adapter: AdapterTrainConfig
    exclude_unseen: bool = True
    threads: int = 2
    # Standardise the VAE's latents per channel before the denoiser sees them (stats measured once after
    # the VAE stage, stored in the bundle): docs/fidelity.md, "Latent standardisation".
    standardise_latents: bool = False
    # Clips per seen style on non-locomotion content (data.corpus.style_contents) added to the adapter's style data;
    # 0: the corpus's 100STYLE-layout clips alone, all locomotion and idling as in 100STYLE.
    style_contents: int = 0
    # Blended styles (data.corpus.mixtures: two seen styles' parameters combined) added to the adapter's style data,
    # ``mixture_clips`` locomotion clips each; 0: none.
    style_mixtures: int = 0
    mixture_clips: int = 12
    # Seen styles also kept out of every stage (a validation recipe: data.corpus.styles.VALIDATION_STYLES), and out of
    # the blends; the evaluation's row 5v reads them as the unseen rows read the unseen styles.
    hold_out: tuple[str, ...] = ()

    def blends(self) -> list[Blend]:
        """The blended styles the adapter stage adds (none without ``style_mixtures``); held-out styles blend with
        nothing."""
        if not self.style_mixtures:
            return []
        return plan_blends(self.style_mixtures, styles=[s for s in seen_styles() if s not in self.hold_out])

    def scaled(self, factor: float) -> "Recipe":
        """The same recipe with every stage's step count multiplied by ``factor`` (quick runs, tests)."""
        def scale(stage):
            loop = stage.loop
            per_cycle = max(1, int(round(loop.steps / loop.cycles * factor)))
            steps = per_cycle * loop.cycles
            new_loop = dataclasses.replace(loop, steps=steps, log_every=max(1, min(loop.log_every, steps)),
                                           save_every=max(1, min(loop.save_every, steps)))
            return dataclasses.replace(stage, loop=new_loop)
        return dataclasses.replace(self, vae=scale(self.vae), denoiser=scale(self.denoiser), adapter=scale(self.adapter))

    def to_dict(self) -> dict:
        d = {"name": self.name, "model": self.model.to_dict(), "exclude_unseen": self.exclude_unseen,
             "threads": self.threads, "standardise_latents": self.standardise_latents}
        if self.style_contents:  # written when set, so the recipes before it keep their recipe.json
            d["style_contents"] = self.style_contents
        if self.style_mixtures:
            d["style_mixtures"], d["mixture_clips"] = self.style_mixtures, self.mixture_clips
        if self.hold_out:
            d["hold_out"] = list(self.hold_out)
        for stage in ("vae", "denoiser", "adapter"):
            d[stage] = dataclasses.asdict(getattr(self, stage))
        return d


# The adapter's learning rate is above the paper's 1e-4 because this recipe runs fewer steps.
# Fidelity fixes (measured in docs/fidelity.md): the schedule is rescaled to zero terminal SNR
# (ModelConfig.embedded); the VAE sees half its batches from the style clips, its loss adds the root
# height and the clip-mean posture in metres, and it trains on 64-frame windows: on 196-frame windows it
# decoded every pelvis height, trunk lean and stance width at the content mean (effect ratio 0.00-0.18
# after 1,500 steps), on 64-frame windows a fresh VAE reaches ~1.0 for Crouched and LeanLeft in 500
# steps. The backbone is trained on content clips only, as the paper's SALAD is on HumanML3D: style clips
# captioned with their content alone taught the text "walks forward" to mean the average of 27 styles.
# 100STYLE trains the adapter only.
# The fifth shipped recipe (bundle 2c3fa779): SALAD's positions alone in the denoiser. The experiments below that
# name it were run on that bundle's backbone.
EMBEDDED_V5 = Recipe(
    name="embedded-v5",
    model=ModelConfig.embedded(),
    vae=VAETrainConfig(loop=LoopConfig(steps=VAE_STEPS, lr=1e-3, log_every=50, save_every=200),
                       joint_weight=2.0, global_weight=0.5, foot_weight=4.0, root_height_weight=5.0,
                       posture_weight=4.0, style_share=0.5, window_frames=64),
    denoiser=DenoiserTrainConfig(loop=LoopConfig(steps=6000, lr=5e-4, log_every=50, save_every=200,
                                                 decay_start=0.5, cycles=2), style_share=0.0),
    adapter=AdapterTrainConfig(loop=LoopConfig(steps=1000, lr=5e-4, log_every=50, save_every=200)),
)
# The shipped recipe (bundle 3f963698): "embedded-v5" with rotary embeddings on the denoiser's temporal attention,
# still predicting v as SALAD does (docs/fidelity.md, "After: bundle 3f963698"). Without them the
# attention cannot weigh frames by their offset and the samples skate (gait probe FSR 0.749 -> 0.480 at w_text 3,
# plant ratio 0.14 -> 0.78); the x0 rotary backbone (6dc92c90) fixed the gait too but halved the style under text
# CFG, where v-prediction keeps it (ladder median, guided: 0.94 here, 0.82 for 2c3fa779, 8 clips per style).
_VROPE_MODEL = ModelConfig.embedded().replace(denoiser=ModelConfig.embedded().denoiser.replace(temporal_rope=True))
EMBEDDED = dataclasses.replace(EMBEDDED_V5, name="embedded", model=_VROPE_MODEL)
# The fourth shipped recipe (bundle b3a51727): as "embedded-v5" with the denoiser's first cycle only (3,000 steps).
# Its clips skated (FSR 0.49): their gait was irregular, the stance foot never still (docs/fidelity.md).
EMBEDDED_V4 = dataclasses.replace(
    EMBEDDED_V5, name="embedded-v4",
    denoiser=dataclasses.replace(EMBEDDED.denoiser, loop=dataclasses.replace(EMBEDDED.denoiser.loop, steps=3000, cycles=1)))
# The third shipped recipe (bundle 3f5cde2d): as "embedded-v5" with 1,500 VAE steps on 196-frame windows.
EMBEDDED_V3 = dataclasses.replace(
    EMBEDDED_V4, name="embedded-v3",
    vae=dataclasses.replace(EMBEDDED.vae, window_frames=196, loop=dataclasses.replace(EMBEDDED.vae.loop, steps=1500)))
# The paper's SupCon ablation (Table 3, tab:ablation): the same backbone and adapter steps, L_vel only.
# Trained with ``--backbone-from`` the shipped bundle, so only the adapter differs.
EMBEDDED_NO_SUPCON = dataclasses.replace(EMBEDDED, name="embedded-nosupcon",
                                         adapter=dataclasses.replace(EMBEDDED.adapter, supcon=False))
# The second shipped recipe (bundle c31a112b): SALAD's schedule (ᾱ_999 = 0.0047), backbone on content +
# style clips, no root-height term; its clips carried no style. Kept to reproduce that failure (on the
# current, SALAD-conformant timestep embedding, so not bit for bit that bundle).
EMBEDDED_V2 = dataclasses.replace(
    EMBEDDED_V5, name="embedded-v2", model=ModelConfig.embedded().replace(diffusion=DiffusionConfig()),
    vae=dataclasses.replace(EMBEDDED.vae, root_height_weight=0.0, posture_weight=0.0, style_share=0.25,
                            window_frames=196, loop=dataclasses.replace(EMBEDDED.vae.loop, steps=1800)),
    denoiser=dataclasses.replace(EMBEDDED.denoiser, style_share=0.25,
                                 loop=dataclasses.replace(EMBEDDED.denoiser.loop, steps=6000, cycles=1)))
# Tried, not shipped (docs/fidelity.md, "A foot-contact term"): "embedded-v5" with a third 3,000-step denoiser cycle adding
# the MDM-style foot-contact term on the decoded x̂0, weighted by ᾱ_t (weight 4: unweighted, the term
# measured 0.17-0.37 m²/s² against the v-loss's 0.40-0.54, and ᾱ_t averages ~0.4 over t); resumes from
# "embedded-v5"'s denoiser at step 6,000.
EMBEDDED_FOOT = dataclasses.replace(
    EMBEDDED_V5, name="embedded-foot",
    denoiser=dataclasses.replace(EMBEDDED.denoiser, foot_weight=4.0, foot_from_step=6000,
                                 loop=dataclasses.replace(EMBEDDED.denoiser.loop, steps=9000, cycles=3)))
# The denoiser stage of the two experiments below: a fresh 2,000-step run, lr held then cosine-decayed over its
# second half, compared against the same run on the shipped VAE's raw latents at width 48.
_DENOISER_2000 = dataclasses.replace(EMBEDDED.denoiser, loop=LoopConfig(steps=2000, lr=5e-4, log_every=100,
                                                                        save_every=250, decay_start=0.5))
# Tried, not shipped (docs/fidelity.md, "Latent standardisation"): per-channel standardised latents of the
# embedded VAE (channel std 0.28-3.16, |mean| up to 4.2): walking FSR 0.733 -> 0.629 at w_text 3, 0.715 -> 0.693
# at w_text 1, root speed 1.26 -> 1.61 m/s.
EMBEDDED_LATNORM = dataclasses.replace(EMBEDDED_V5, name="embedded-latnorm", standardise_latents=True,
                                       denoiser=_DENOISER_2000)
# Tried, not shipped (docs/fidelity.md, "Width"): the same denoiser at width 96 (ff 288), twice the shipped
# width: its v-loss ends at 0.48 against width 48's 0.71, but walking FSR is 0.815 at w_text 3 (0.733) and 0.671
# without CFG (0.715), the plant ratio 0.10 / 0.20 (0.08 / 0.16): capacity is not what skates.
EMBEDDED_WIDE = dataclasses.replace(
    EMBEDDED_V5, name="embedded-wide", denoiser=_DENOISER_2000,
    model=ModelConfig.embedded().replace(denoiser=ModelConfig.embedded().denoiser.replace(width=96, ff_dim=288)))
# Tried, not shipped (docs/fidelity.md, "Where the gait is lost"), each run with ``--vae-from`` the shipped bundle: the
# same 2,000-step denoiser predicting x0 instead of v (walking FSR 0.733 -> 0.659 at w_text 3, 0.715 -> 0.621 without
# CFG; the renoised walks keep their rhythm better, the samples have none either way), and that with logit-normal
# timesteps centred at t ~ 690 (worse: FSR 0.877 / 0.668, the low noise levels undertrained).
_X0_MODEL = ModelConfig.embedded().replace(diffusion=ModelConfig.embedded().diffusion.replace(prediction_type="sample"))
EMBEDDED_X0 = dataclasses.replace(EMBEDDED_V5, name="embedded-x0", model=_X0_MODEL, denoiser=_DENOISER_2000)
EMBEDDED_X0_MIDT = dataclasses.replace(
    EMBEDDED_X0, name="embedded-x0-midt",
    denoiser=dataclasses.replace(_DENOISER_2000, timesteps=TimestepSampling(kind="logit_normal", logit_mean=0.8)))
# The cause of the skating (docs/fidelity.md, "The cause"): with SALAD's positions alone (one sinusoid over the
# flattened token index) the temporal attention cannot weigh frames by their offset, and the samples keep the
# initial noise's flat spectrum instead of a gait. Rotary embeddings on the temporal attention fix that: a denoiser
# overfit on 32 walks samples FSR 0.008 with them, 0.780 without. "embedded-x0-rope" is the 2,000-step x0 run with
# them (on the whole corpus still FSR 0.741 / 0.601 at w_text 3 / 1, peak share 0.45 against 0.33 without);
# "embedded-rope" is "embedded-v5"'s stages on that backbone (bundle 6dc92c90, not shipped: backbone FSR 0.305
# against 0.462, but stylized rows 0.444 and row 1 SRA top-1 60.9 against 78.1; docs/fidelity.md).
_ROPE_MODEL = _X0_MODEL.replace(denoiser=_X0_MODEL.denoiser.replace(temporal_rope=True))
EMBEDDED_X0_ROPE = dataclasses.replace(EMBEDDED_X0, name="embedded-x0-rope", model=_ROPE_MODEL)
EMBEDDED_ROPE = dataclasses.replace(EMBEDDED_V5, name="embedded-rope", model=_ROPE_MODEL)
# The adapter on that backbone three times as long (3,000 steps, lr held for half then cosine-decayed): on
# 6dc92c90 the style halved under text CFG at w_text 3 after 1,000 adapter steps (L_vel 0.34). Tried, not shipped
# (bundle 163ec0c1, docs/fidelity.md): L_vel 0.30, but row 1 SRA top-1 51.6 against 60.9, R-Precision 0.484, FSR 0.397.
EMBEDDED_ROPE_A3K = dataclasses.replace(
    EMBEDDED_ROPE, name="embedded-rope-a3k",
    adapter=dataclasses.replace(EMBEDDED.adapter, loop=dataclasses.replace(EMBEDDED.adapter.loop, steps=3000,
                                                                           decay_start=0.5)))
# The previous recipe ("embedded-v5") with prior preservation in the adapter stage: 16 content clips per step beside the 64 style
# targets, under the batch's style embeddings, towards their own targets (AdapterTrainConfig.prior_clips). Tried, not
# shipped (bundle 9112805d, docs/fidelity.md): R-Precision 0.719 (backbone 0.734), but row 1 SRA top-5 57.8 (85.9).
EMBEDDED_PRIOR = dataclasses.replace(EMBEDDED_V5, name="embedded-prior",
                                     adapter=dataclasses.replace(EMBEDDED.adapter, prior_clips=16))
# The previous recipe ("embedded-v5") with the seen styles also on gestures, squats and jumps in the adapter's data (10 clips per style,
# one per action, captioned clip by clip): the corpus's style clips are all locomotion, as 100STYLE's are, so a style
# pulled every prompt towards a walk (stylized R-Precision 0.72x the backbone's). Tried, not shipped (bundle d122e44d,
# docs/fidelity.md): R-Precision 0.578 against 0.531 but row 1 SRA top-1 64.1 against 78.1 (the same exchange as
# w_text 4 on the shipped adapter), unseen top-5 20.3 against 37.5.
EMBEDDED_CONTENTS = dataclasses.replace(EMBEDDED_V5, name="embedded-contents", style_contents=10)
# Tried, not shipped (bundle 9b07058d, docs/fidelity.md, "Blended styles"): seen rows held (top-5 87.1, R-Prec 0.473
# against 0.445), held-out blends kept more of their parents (ladder 0.64 against 0.55), unseen top-5 fell 41.8 -> 29.3.
# The shipped recipe's adapter trained also on 30 blends of two seen styles (data.corpus.mixtures, 12 locomotion clips
# each: 50 training styles instead of 20), so the style encoder reads a style as a place in parameter space rather than
# one of 20 classes: the paper's encoder carries over to held-out styles better the more styles it trains on. 1,500
# adapter steps, since the 20 real styles now fill 40 % of a batch's 16 rather than all of it.
EMBEDDED_MIX = dataclasses.replace(EMBEDDED, name="embedded-mix", style_mixtures=30, mixture_clips=12,
                                   adapter=dataclasses.replace(EMBEDDED.adapter, loop=dataclasses.replace(
                                       EMBEDDED.adapter.loop, steps=1500)))
# Validation recipes: the same with VALIDATION_STYLES also kept out, for eval row 5v (docs/fidelity.md, "Validation
# styles"). Trained with --backbone-from the shipped bundle, whose VAE saw those styles; the adapter never does.
EMBEDDED_VAL = dataclasses.replace(EMBEDDED, name="embedded-val", hold_out=VALIDATION_STYLES)
EMBEDDED_MIX_VAL = dataclasses.replace(EMBEDDED_MIX, name="embedded-mix-val", hold_out=VALIDATION_STYLES)
# The blends without SupCon. SupCon gives each blend a class of its own, as far from both its parents as from any
# other style, so the encoder cannot place a blend between them; without it L_vel alone decides where a blend's
# embedding goes, and a reference the adapter never saw may land where its parameters put it, not on one class.
# Read on row 5v only (docs/fidelity.md, "The second validation set"): 33.2 ± 5.8 top-5 against embedded-val's 28.1 ±
# 5.5, under the 36.1 its rule asked for, so it was not trained on all seen styles.
EMBEDDED_MIX_NOSUPCON = dataclasses.replace(EMBEDDED_MIX, name="embedded-mix-nosupcon",
                                            adapter=dataclasses.replace(EMBEDDED_MIX.adapter, supcon=False))
EMBEDDED_MIX_NOSUPCON_VAL = dataclasses.replace(EMBEDDED_MIX_NOSUPCON, name="embedded-mix-nosupcon-val",
                                                hold_out=VALIDATION_STYLES)
# Embedding noise on f_ψ's input (AdapterTrainConfig.style_noise; σ 0.08 moves a unit 64-d embedding by 0.64 on
# average, cosine about 0.84 to its own, about the gap to a seen style's nearest neighbour). Read on row 5v only
# (docs/fidelity.md, "Where an unseen style is lost"): 25.4 ± 5.3 top-5 against embedded-val's 28.1 ± 5.5, under
# the 36.1 its rule asked for, so it was not trained on all seen styles.
EMBEDDED_SNOISE = dataclasses.replace(EMBEDDED, name="embedded-snoise",
                                      adapter=dataclasses.replace(EMBEDDED.adapter, style_noise=0.08))
EMBEDDED_SNOISE_VAL = dataclasses.replace(EMBEDDED_SNOISE, name="embedded-snoise-val", hold_out=VALIDATION_STYLES)
RECIPES = {r.name: r for r in (EMBEDDED, EMBEDDED_MIX, EMBEDDED_VAL, EMBEDDED_MIX_VAL, EMBEDDED_MIX_NOSUPCON,
                               EMBEDDED_MIX_NOSUPCON_VAL, EMBEDDED_SNOISE, EMBEDDED_SNOISE_VAL, EMBEDDED_V5, EMBEDDED_CONTENTS, EMBEDDED_PRIOR, EMBEDDED_ROPE, EMBEDDED_ROPE_A3K, EMBEDDED_X0_ROPE,
                               EMBEDDED_LATNORM, EMBEDDED_WIDE, EMBEDDED_X0, EMBEDDED_X0_MIDT, EMBEDDED_FOOT,
                               EMBEDDED_NO_SUPCON, EMBEDDED_V4, EMBEDDED_V3, EMBEDDED_V2)}


def run_recipe(recipe: Recipe, corpus_dir: str | Path, run_dir: str | Path,
               log: Callable[[str], None] = print, vae_from: ModelBundle | None = None,
               backbone_from: ModelBundle | None = None) -> tuple[ModelBundle, dict]:
    """Train the three stages in order on ``corpus_dir`` (HumanML3D + 100STYLE layouts), resuming each.

    ``vae_from`` replaces the VAE stage by that bundle's trained VAE (same VAE config and normalisation
    required): the denoiser and adapter of a recipe can then be retrained on a VAE already measured.
    ``backbone_from`` takes both the VAE and the denoiser of a bundle (same configs, schedule and normalisation
    required) and trains the adapter alone: the adapter experiments of docs/fidelity.md on the shipped backbone.
    Returns the trained bundle (normalisation = the content training split's Mean/Std) and the loss history
    (``history["vae_from"]`` / ``history["backbone_from"]`` = the source bundle's content hash when given).
    """
    if vae_from is not None and backbone_from is not None:
        raise InputError("backbone_from", "give the VAE's source once", expected="vae_from or backbone_from",
                         found="both")
    torch.set_num_threads(recipe.threads)
    corpus_dir, run_dir = Path(corpus_dir), Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text(run_dir / "recipe.json", json.dumps(recipe.to_dict(), indent=1))
    content = ContentSet(corpus_dir / "humanml3d", split="train")
    unseen = kept_out(recipe, corpus_dir)
    styles = StyleSet(corpus_dir / "100style", content.mean, content.std, exclude=unseen)
    log(f"data: {len(content)} content clips, {len(styles.styles)} seen styles (kept out: {', '.join(unseen) or 'none'})")
    adapter_styles, extra = styles, []
    if recipe.style_contents:
        extra.append(run_dir / "style_contents")
        write_style_contents(extra[-1], per_style=recipe.style_contents)
        log(f"adapter style data: + {recipe.style_contents} clips per seen style on other content ({extra[-1]})")
    if recipe.style_mixtures:
        extra.append(run_dir / "style_mixtures")
        write_style_mixtures(extra[-1], recipe.style_mixtures, per_style=recipe.mixture_clips, blends=recipe.blends())
        log(f"adapter style data: + {recipe.style_mixtures} blends of two seen styles, {recipe.mixture_clips} clips "
            f"each ({extra[-1]})")
    if extra:
        adapter_styles = StyleSet(corpus_dir / "100style", content.mean, content.std, exclude=unseen, extra=tuple(extra))
    bundle = ModelBundle.create(recipe.model, seed=0, mean=torch.from_numpy(content.mean), std=torch.from_numpy(content.std))
    vae, denoiser, style_encoder, hyperlora = bundle.vae, bundle.denoiser, bundle.style_encoder, bundle.hyperlora
    text_encoder = bundle.text_encoder
    schedule = DDIMSchedule.from_config(recipe.model.diffusion)  # the bundle records it; sampling reads it back
    history, times = {}, {}
    if backbone_from is not None:  # its VAE is checked below, as vae_from
        for part in ("denoiser", "diffusion"):
            if getattr(backbone_from.config, part) != getattr(recipe.model, part):
                raise InputError("backbone_from", f"the bundle's {part} is not the recipe's", field=f"config.{part}",
                                 expected=str(getattr(recipe.model, part).to_dict()),
                                 found=str(getattr(backbone_from.config, part).to_dict()))
        vae_from = backbone_from
        history["backbone_from"] = backbone_from.content_hash()
    if vae_from is not None:
        _check_vae_source(vae_from, recipe, content)
        history["vae_from"] = vae_from.content_hash()

    def vae_stage():
        if vae_from is not None:
            vae.load_state_dict(vae_from.vae.state_dict())
            vae.eval()
            log(f"[vae] taken from bundle {history['vae_from'][:8]}; not trained")
            state = TrainState()
        else:
            state = train_vae(vae, content, styles, recipe.vae, run_dir / "vae", log)
        if recipe.standardise_latents:  # recomputed on every (resumed) run: a function of the VAE and the data
            vae.eval()
            vae.set_latent_stats(*latent_statistics(vae, content))
            log(f"latents standardised: channel std {float(vae.latent_std.min()):.2f}-{float(vae.latent_std.max()):.2f}, "
                f"|mean| up to {float(vae.latent_mean.abs().max()):.2f}")
        return state

    def denoiser_stage():
        if backbone_from is not None:
            denoiser.load_state_dict(backbone_from.denoiser.state_dict())
            log(f"[denoiser] taken from bundle {history['backbone_from'][:8]}; not trained")
            return TrainState()
        return train_denoiser(denoiser, vae, text_encoder, content, styles, recipe.denoiser, run_dir / "denoiser",
                              schedule=schedule, log=log)

    for name, run in (
        ("vae", vae_stage),
        ("denoiser", denoiser_stage),
        ("adapter", lambda: train_adapter(style_encoder, hyperlora, denoiser, vae, text_encoder, adapter_styles,
                                          recipe.adapter, run_dir / "adapter", schedule=schedule, log=log,
                                          content=content)),
    ):
        started = time.perf_counter()
        state = run()
        times[name] = time.perf_counter() - started
        history[name] = state.losses
    bundle.eval()
    # Not a stage: a function of the trained f_θ and the data (seconds here), so it is recomputed on every run.
    bundle.style_prototypes = training_style_prototypes(bundle, corpus_dir / "100style", unseen, log=log)
    history["seconds"] = times
    write_text(run_dir / "history.json", json.dumps(history, indent=1))
    return bundle, history


def kept_out(recipe: Recipe, corpus_dir: str | Path) -> list[str]:
    """The styles no stage of ``recipe`` trains on: the corpus's unseen styles (when excluded) and the recipe's
    held-out ones."""
    unseen = Style100(Path(corpus_dir) / "100style").unseen_styles() if recipe.exclude_unseen else []
    return unseen + [s for s in recipe.hold_out if s not in unseen]


def _check_vae_source(source: ModelBundle, recipe: Recipe, content: ContentSet) -> None:
    """A borrowed VAE must be the recipe's kind and have been trained on the same normalised features."""
    if source.config.vae != recipe.model.vae:
        raise InputError("vae_from", "the bundle's VAE is not the recipe's", field="config.vae",
                         expected=str(recipe.model.vae.to_dict()), found=str(source.config.vae.to_dict()))
    for name, want in (("mean", content.mean), ("std", content.std)):
        have = getattr(source, name).numpy()
        if have.shape != want.shape or not np.allclose(have, want, rtol=1e-5, atol=1e-6):
            raise InputError("vae_from", "the bundle was trained on other feature statistics than this corpus's",
                             field=name, expected="the content training split's Mean.npy / Std.npy",
                             found=f"max difference {float(np.abs(have - want).max()) if have.shape == want.shape else have.shape}")
    if recipe.standardise_latents or source.vae.standardises_latents:
        raise InputError("vae_from", "borrowing a VAE with standardised latents is not supported",
                         field="standardise_latents", expected="False, and a source VAE without latent statistics",
                         found=f"recipe {recipe.standardise_latents}, source {source.vae.standardises_latents}")
