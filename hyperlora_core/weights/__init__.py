"""Weights that ship with the package: the embedded bundle trained on the embedded corpus.

Reproduce them with ``python jobs/train.py --recipe embedded`` (see the README for its wall time).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError

EMBEDDED_DIR = Path(__file__).resolve().parent / "embedded"
# The shipped bundle's CFG weights, chosen on seen styles (docs/fidelity.md): at the paper's 7.5 / 1.5 its text
# term drowns the style; 3 / 2 keeps the style (SRA top-5 84 %) with more of the text than 1.5 / 2 (stylized
# R-Precision 0.469 vs 0.297). hyperlora_core/pipeline/configs/embedded_*.yaml repeat them.
EMBEDDED_W_TEXT, EMBEDDED_W_STYLE = 3.0, 2.0
# Foot-contact guidance (SamplerConfig.foot_lambda) at the step that brought the evaluation's stylized foot
# skating from 0.432 to 0.067 with SRA top-5 within its interval (87.5 -> 85.9) and stylized walks at 0.75 m/s
# against 1.00 unguided (docs/fidelity.md, "Foot-contact guidance on 3f963698"). The augment and transfer jobs'
# embedded configs use it.
EMBEDDED_FOOT_LAMBDA = 1.0
# Style-encoder guidance stays the paper's (latent space, step 0.75). Through the decoded motion
# (SamplerConfig.guidance_space "motion", opt-in) at step 3 it gives row 1 SRA top-1 / top-5 84.4 / 92.2 against
# 73.4 / 85.9, but an evaluator that has seen styles puts its R-Precision at 0.53x the backbone's against 0.84x
# here (real styled clips: 0.89x): it buys style with content (docs/fidelity.md, "Style guidance through the
# decoded motion").
EMBEDDED_GUIDANCE_SPACE, EMBEDDED_GUIDANCE_LAMBDA = "latent", 0.75
# Each reference's FiLM factors are fitted to it at sampling time (300 Adam steps under its caption,
# diffusion/reference_fit.py), and a style row is guided by text CFG inside the stylized model at w_text 2 (rows
# without a style keep w_text 3). Chosen on the held-out validation styles (row 5v, 67.2 % top-5, and their walks
# in the ladder) by a rule written before the rows, then read once on this bundle at 256 prompts: seen top-5 84.8 %
# (top-1 69.5) against 87.1 (71.1) under f_ψ at w 3 / 2, unseen 68.8 % against 41.8, FID 2.9x the backbone's against
# 4.8x, R-Precision 0.58x against 0.56x (docs/fidelity.md, "The w_text dial inside the stylized model"). It costs
# 25-31 s a reference on one CPU thread, once per reference (cached).
EMBEDDED_STYLE_CFG, EMBEDDED_W_TEXT_STYLIZED = "stylized", 2.0
EMBEDDED_REFERENCE_FIT_STEPS, EMBEDDED_REFERENCE_FIT_PROMPT = 300, "caption"
# Only a reference outside the styles f_ψ trained on is fitted (SamplerConfig.reference_fit_gate, the bundle's style
# prototypes); one inside keeps f_ψ's factors, learned from all of its style's clips rather than the one. Read by a
# rule written first (docs/fidelity/gate_rule.md; docs/fidelity.md, "The reference-fit gate"): the validation and
# unseen rows' references are all outside, so those rows are the fit's; the seen rows' are all inside, and every
# seen style then keeps >= 0.54 of its corpus effect in the joints (HighKnees 0.55, against 0.23 fitted).
EMBEDDED_REFERENCE_FIT_GATE = True


def embedded_sampler(**overrides):
    """The shipped bundle's measured sampler, the one source of the values above for the evaluation protocol and
    the training report's style strip (``overrides`` replace fields, e.g. ``steps``). ``SamplerConfig()`` keeps the
    paper's values for bundles that are not this one."""
    from ..diffusion.config import SamplerConfig

    base = dict(w_text=EMBEDDED_W_TEXT, w_style=EMBEDDED_W_STYLE, foot_lambda=EMBEDDED_FOOT_LAMBDA,
                guidance_space=EMBEDDED_GUIDANCE_SPACE, guidance_lambda=EMBEDDED_GUIDANCE_LAMBDA,
                style_cfg=EMBEDDED_STYLE_CFG, w_text_stylized=EMBEDDED_W_TEXT_STYLIZED,
                reference_fit_steps=EMBEDDED_REFERENCE_FIT_STEPS, reference_fit_prompt=EMBEDDED_REFERENCE_FIT_PROMPT,
                reference_fit_gate=EMBEDDED_REFERENCE_FIT_GATE)
    return SamplerConfig(**{**base, **overrides})


def load_embedded_bundle(text_encoder=None):
    """The shipped :class:`~hyperlora_core.models.bundle.ModelBundle` (hash-checked on load)."""
    from ..models.bundle import ModelBundle

    if not (EMBEDDED_DIR / "config.json").is_file():
        raise InputError(str(EMBEDDED_DIR), "the embedded weights are not installed",
                         expected="config.json and *.safetensors written by jobs/train.py --recipe embedded",
                         found="no config.json")
    return ModelBundle.load(EMBEDDED_DIR, text_encoder=text_encoder)
