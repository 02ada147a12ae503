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


def load_embedded_bundle(text_encoder=None):
    """The shipped :class:`~hyperlora_core.models.bundle.ModelBundle` (hash-checked on load)."""
    from ..models.bundle import ModelBundle

    if not (EMBEDDED_DIR / "config.json").is_file():
        raise InputError(str(EMBEDDED_DIR), "the embedded weights are not installed",
                         expected="config.json and *.safetensors written by jobs/train.py --recipe embedded",
                         found="no config.json")
    return ModelBundle.load(EMBEDDED_DIR, text_encoder=text_encoder)
