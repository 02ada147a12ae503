"""The weights that ship with the package load, match their recorded hashes, and generate motion."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.diffusion.generate import generate
from hyperlora_core.motion.skeleton import BONE_LENGTHS, bone_lengths
from hyperlora_core.weights import EMBEDDED_DIR, load_embedded_bundle


@pytest.fixture(scope="module")
def bundle():
    return load_embedded_bundle()


def test_shipped_bundle_is_small_and_hash_checked(bundle):
    size = sum(p.stat().st_size for p in EMBEDDED_DIR.glob("*.safetensors"))
    assert size < 10 * 2**20
    recorded = json.loads((EMBEDDED_DIR / "config.json").read_text())["content_hash"]
    assert bundle.content_hash() == recorded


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
