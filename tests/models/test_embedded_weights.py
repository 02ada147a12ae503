"""The weights that ship with the package load, match their recorded hashes, and generate motion."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import generate
from hyperlora_core.motion.skeleton import BONE_LENGTHS, bone_lengths
from hyperlora_core.weights import (EMBEDDED_DIR, EMBEDDED_FOOT_LAMBDA, EMBEDDED_GUIDANCE_LAMBDA,
                                   EMBEDDED_GUIDANCE_SPACE, EMBEDDED_REFERENCE_FIT_GATE, EMBEDDED_REFERENCE_FIT_PROMPT,
                                   EMBEDDED_REFERENCE_FIT_STEPS, EMBEDDED_STYLE_CFG, EMBEDDED_W_STYLE,
                                   EMBEDDED_W_TEXT, EMBEDDED_W_TEXT_STYLIZED, load_embedded_bundle)


@pytest.fixture(scope="module")
def bundle():
    return load_embedded_bundle()


def test_shipped_bundle_is_small_and_hash_checked(bundle):
    size = sum(p.stat().st_size for p in EMBEDDED_DIR.glob("*.safetensors"))
    assert size < 10 * 2**20
    recorded = json.loads((EMBEDDED_DIR / "config.json").read_text())["content_hash"]
    assert bundle.content_hash() == recorded


def test_shipped_bundle_has_the_config_of_the_recipe_its_report_names(bundle):
    """``jobs/train.py --recipe <name>`` reproduces the shipped weights only if the recipe still builds this model."""
    from hyperlora_core.training.recipe import RECIPES

    report = json.loads((EMBEDDED_DIR / "training_report.json").read_text())
    assert bundle.config == RECIPES[report["recipe"]].model
    assert report["content_hash"] == bundle.content_hash()


def test_shipped_bundle_generates_finite_motion_that_depends_on_the_style(bundle, tiny_corpus):
    from hyperlora_core.data import Style100

    styles = Style100(tiny_corpus / "100style")
    ref = styles.get(styles.ids_for_style("ArmsAboveHead")[0]).features[:120]
    result = generate(bundle, ["a person walks forward."] * 2, [None, ref], [80, 80], [3, 3],
                      SamplerConfig(steps=4))
    a, b = result.joints
    assert a.shape == b.shape == (80, 22, 3) and np.isfinite(a).all() and np.isfinite(b).all()
    assert np.abs(a - b).max() > 1e-3  # the style reference changes the clip
    # joints come from features of a model, not the skeleton: bones are close to, not at, target
    assert np.abs(bone_lengths(a)[:, 1:] - BONE_LENGTHS[1:]).mean() < 0.1


def _style_effect(bundle, corpus, style: str, statistic, n: int = 3) -> tuple[float, float]:
    """Mean ``statistic`` of n clips of "a person walks forward." without and with the first ``style`` clip as
    reference: same prompt, seeds and the bundle's own CFG weights, judged in the joints."""
    from hyperlora_core.data import Style100

    styles = Style100(corpus / "100style")
    ref = styles.get(styles.ids_for_style(style)[0]).features[:120]
    out = generate(bundle, ["a person walks forward."] * 2 * n, [None] * n + [ref] * n, [80] * 2 * n,
                   list(range(n)) * 2, SamplerConfig(steps=10, w_text=EMBEDDED_W_TEXT, w_style=EMBEDDED_W_STYLE))
    return (float(np.mean([statistic(j) for j in out.joints[:n]])),
            float(np.mean([statistic(j) for j in out.joints[n:]])))


def test_shipped_bundle_raises_the_arms_for_an_arms_above_head_reference(bundle, tiny_corpus):
    from hyperlora_core.motion.style_stats import wrist_above_head

    plain, styled = _style_effect(bundle, tiny_corpus, "ArmsAboveHead", wrist_above_head)
    # the corpus's ArmsAboveHead walks hold the wrists 0.98 m higher than Neutral ones (docs/fidelity.md)
    assert styled - plain > 0.4, (plain, styled)


def test_the_embedded_job_configs_sample_with_the_bundles_measured_weights():
    import yaml

    from hyperlora_core.pipeline.entry import DEFAULT_CONFIGS

    assert len(DEFAULT_CONFIGS) == 2
    for path in DEFAULT_CONFIGS.values():
        sampler = yaml.safe_load(path.read_text())["sampler"]
        assert (sampler["w_text"], sampler["w_style"]) == (EMBEDDED_W_TEXT, EMBEDDED_W_STYLE), path.name
    # both jobs guide the feet as measured; style guidance is the paper's, which SamplerConfig's defaults are
    assert (EMBEDDED_FOOT_LAMBDA, EMBEDDED_GUIDANCE_SPACE, EMBEDDED_GUIDANCE_LAMBDA) == (1.0, "latent", 0.75)
    assert (SamplerConfig().guidance_space, SamplerConfig().guidance_lambda) == (EMBEDDED_GUIDANCE_SPACE,
                                                                                EMBEDDED_GUIDANCE_LAMBDA)
    for path in DEFAULT_CONFIGS.values():
        sampler = yaml.safe_load(path.read_text())["sampler"]
        assert sampler["foot_lambda"] == EMBEDDED_FOOT_LAMBDA, path.name
        assert "guidance_space" not in sampler and "guidance_lambda" not in sampler, path.name


def test_the_augment_job_and_the_evaluation_fit_each_reference_and_guide_inside_the_stylized_model():
    """The generation defaults (augment job, evaluation) are the measured reference fit and stylized CFG; the
    transfer job keeps the 3-way rule on f_ψ (its restyling was not measured under the fit)."""
    import yaml

    from hyperlora_core.eval.protocol import EvalSettings
    from hyperlora_core.pipeline.config import AugmentConfig, TransferConfig
    from hyperlora_core.pipeline.entry import DEFAULT_CONFIGS

    want = dict(style_cfg=EMBEDDED_STYLE_CFG, w_text_stylized=EMBEDDED_W_TEXT_STYLIZED,
                reference_fit_steps=EMBEDDED_REFERENCE_FIT_STEPS, reference_fit_prompt=EMBEDDED_REFERENCE_FIT_PROMPT,
                reference_fit_gate=EMBEDDED_REFERENCE_FIT_GATE)
    assert want == dict(style_cfg="stylized", w_text_stylized=2.0, reference_fit_steps=300,
                        reference_fit_prompt="caption", reference_fit_gate=True)
    augment = yaml.safe_load(DEFAULT_CONFIGS[AugmentConfig].read_text())["sampler"]
    assert {k: augment[k] for k in want} == want
    evaluation = EvalSettings().sampler
    assert {k: getattr(evaluation, k) for k in want} == want and evaluation.w_text == EMBEDDED_W_TEXT
    transfer = yaml.safe_load(DEFAULT_CONFIGS[TransferConfig].read_text())["sampler"]
    assert not set(want) & set(transfer)


def test_shipped_bundle_places_its_trained_styles_and_the_gate_keeps_their_clips_on_f_psi(bundle, tiny_corpus):
    """The shipped bundle carries the prototypes of the 20 styles its adapter trained on (the corpus's unseen styles
    kept out); a clip of a trained style is inside them, and a seen-style row is then sampled with f_ψ's factors."""
    import torch

    from hyperlora_core.data import Style100
    from hyperlora_core.diffusion.generate import encode_style_refs, fitted_references
    from hyperlora_core.weights import embedded_sampler

    protos = bundle.style_prototypes
    styles = Style100(tiny_corpus / "100style")
    assert set(protos.names) == set(styles.styles()) - set(styles.unseen_styles()) and len(protos.names) == 20
    assert protos.quantile == 0.05 and 0.9 < protos.threshold < 1.0
    refs = [styles.get(styles.ids_for_style(s)[0]).features for s in ("Crouched", "ArmsAboveHead", "Zombie")]
    with torch.no_grad():
        emb = encode_style_refs(bundle, refs)
    assert not fitted_references(bundle, embedded_sampler(), emb).any()
    names = [protos.names[int(i)] for i in protos.nearest(emb)[0]]
    assert names == ["Crouched", "ArmsAboveHead", "Zombie"]


def test_shipped_bundle_crouches_for_a_crouched_reference(bundle, tiny_corpus):
    """Whole-body height, the style the previous VAE could not carry: the pelvis goes down."""
    from hyperlora_core.motion.style_stats import pelvis_height

    plain, styled = _style_effect(bundle, tiny_corpus, "Crouched", pelvis_height)
    # the corpus's Crouched walks carry the pelvis 0.178 m lower than Neutral ones (docs/fidelity.md); measured
    # here 0.080 m at 10 steps and the bundle's 3 / 2 weights, the previous bundle's VAE gave 0.001 m
    assert plain - styled > 0.05, (plain, styled)
