"""Training batches: unit lengths, masks, normalisation, and the paper's style-batch recipe."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.motion.skeleton import FRAME_UNIT, MAX_FRAMES
from hyperlora_core.training.data import ContentSet, StyleSet, random_window, unit_length


@pytest.fixture(scope="module")
def sets(tiny_corpus):
    content = ContentSet(tiny_corpus / "humanml3d")
    styles = StyleSet(tiny_corpus / "100style", content.mean, content.std)
    return content, styles


def test_content_batches_are_padded_unit_length_windows_with_captions(sets):
    content, _ = sets
    batch = content.sample(np.random.default_rng(0), 16)
    assert batch.features.shape[0] == 16 and batch.features.shape[2] == 263
    assert all(n % FRAME_UNIT == 0 and 40 <= n <= MAX_FRAMES for n in batch.lengths)
    for row, n in zip(batch.mask, batch.lengths):
        assert row[:n].all() and not row[n:].any()
    assert all(isinstance(t, str) and t for t in batch.texts)
    assert np.all(batch.features[~batch.mask] == 0)


def test_text_dropout_blanks_captions_at_the_asked_rate(sets):
    content, _ = sets
    texts = content.sample(np.random.default_rng(1), 400, text_dropout=0.1).texts
    assert 0.05 < sum(t == "" for t in texts) / len(texts) < 0.15


def test_style_batches_pair_each_target_with_another_clip_of_its_style(sets):
    _, styles = sets
    batch = styles.sample(np.random.default_rng(2), n_styles=5, per_style=4, text_dropout=0.0)
    assert batch.features.shape[0] == 20 and batch.reference.features.shape[0] == 20
    assert len(set(batch.labels.tolist())) == 5
    assert (np.bincount(batch.labels)[np.unique(batch.labels)] == 4).all()
    np.testing.assert_array_equal(batch.reference.labels, batch.labels)
    same = [np.array_equal(batch.features[i], batch.reference.features[i]) for i in range(20)]
    assert not any(same)
    assert all(batch.texts)


def test_unseen_styles_can_be_kept_out(sets, tiny_corpus):
    content, _ = sets
    from hyperlora_core.data.corpus import UNSEEN_STYLES

    seen = StyleSet(tiny_corpus / "100style", content.mean, content.std, exclude=list(UNSEEN_STYLES))
    assert not set(seen.styles) & set(UNSEEN_STYLES)


def test_windows_fit_the_unit_and_the_limit():
    rng = np.random.default_rng(3)
    assert unit_length(197) == 196 and unit_length(43) == 40
    assert len(random_window(np.zeros((350, 263)), rng)) == 196
    with pytest.raises(ValueError, match="shorter"):
        random_window(np.zeros((30, 263)), rng)
