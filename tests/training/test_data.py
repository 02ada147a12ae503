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


def test_extra_style_folders_add_clips_captioned_from_their_own_texts(sets, tiny_corpus, tmp_path):
    from hyperlora_core.data.corpus.style_contents import write_style_contents

    content, base = sets
    extra = tmp_path / "contents"
    write_style_contents(extra, per_style=2, actions=("wave", "squat"))
    both = StyleSet(tiny_corpus / "100style", content.mean, content.std, extra=(extra,))
    assert both.styles == base.styles and both.labels == base.labels
    for style in ("Crouched", "Neutral"):
        assert len(both.by_style[style]) == len(base.by_style[style]) + 2
        own = [caps for _, code, caps in both.by_style[style] if code in ("WAVE", "SQUAT")]
        assert len(own) == 2 and all(len(c) == 3 for c in own)
        assert all(caps is None for _, code, caps in base.by_style[style])
    batch = both.sample(np.random.default_rng(4), n_styles=len(both.styles), per_style=8, text_dropout=0.0)
    waved = [t for t in batch.texts if "wave" in t]
    assert waved, batch.texts  # a gesture target is captioned by its own file, not "a person moves."
    from hyperlora_core.training.data import CONTENT_CAPTIONS, GENERIC_CAPTION

    code_captions = {c for caps in CONTENT_CAPTIONS.values() for c in caps}
    assert GENERIC_CAPTION not in batch.texts and not set(waved) & code_captions


def test_an_extra_folder_that_labels_a_style_otherwise_is_refused(sets, tiny_corpus, tmp_path):
    import shutil

    from hyperlora_core.data.corpus.style_contents import write_style_contents
    from hyperlora_core.errors import InputError

    content, _ = sets
    extra = tmp_path / "contents"
    write_style_contents(extra, per_style=2, actions=("wave",))
    names = extra / "100STYLE_name_dict_Filter.txt"
    names.write_text(names.read_text().replace("Crouched_WAVE_00.bvh 1", "Crouched_WAVE_00.bvh 9")
                     .replace("Crouched_WAVE_01.bvh 1", "Crouched_WAVE_01.bvh 9"))
    with pytest.raises(InputError, match="a style has another label than in the first folder") as err:
        StyleSet(tiny_corpus / "100style", content.mean, content.std, extra=(extra,))
    assert str(extra) in str(err.value) and "Crouched" in str(err.value) and "9" in str(err.value)
    bad = tmp_path / "bad"
    shutil.copytree(extra, bad)
    (bad / "texts" / "015000.txt").write_text("no hashes here\n")
    names = bad / "100STYLE_name_dict_Filter.txt"
    names.write_text("\n".join(l for l in names.read_text().splitlines() if "Crouched" not in l) + "\n")
    with pytest.raises(InputError, match="015000.txt"):
        StyleSet(tiny_corpus / "100style", content.mean, content.std, extra=(bad,))
