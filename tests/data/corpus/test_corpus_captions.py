"""Captions read like HumanML3D's and are written in its ``caption#tokens#from#to`` format."""
from __future__ import annotations

import re

import numpy as np
import pytest

from hyperlora_core.data.corpus import ACTION_NAMES, ACTIONS
from hyperlora_core.data.corpus.captions import (LEXICON, caption_action, caption_line, make_captions, mirror_caption,
                                                 tokens)
from hyperlora_core.data.humanml3d import parse_caption_line

LINE = re.compile(r"^[^#]+#(\S+/[A-Z]+)( \S+/[A-Z]+)*#0\.0#0\.0$")
POS = {"ADJ", "ADP", "ADV", "AUX", "CCONJ", "DET", "INTJ", "NOUN", "NUM", "PRON", "SCONJ", "VERB"}


@pytest.mark.parametrize("action", ACTION_NAMES)
def test_captions_parse_and_every_word_is_in_the_lexicon(action):
    for seed in range(25):
        rng = np.random.default_rng(seed)
        params = ACTIONS[action].sample(rng)
        captions = make_captions(action, params, rng, 3)
        assert len(captions) == 3 and len(set(captions)) >= 2
        for text in captions:
            words = re.findall(r"[a-z0-9]+", text)
            assert words and all(w in LEXICON for w in words), text
            line = caption_line(text)
            assert LINE.match(line), line
            caption = parse_caption_line(line, "<test>", 1)  # the dataset reader accepts it
            assert caption.text == text and caption.whole_clip
            assert all(t.rsplit("/", 1)[1] in POS for t in caption.tokens)


def test_tokens_use_lemmas_like_humanml3d():
    assert tokens("the person kicks with their left foot.") == [
        "the/DET", "person/NOUN", "kick/VERB", "with/ADP", "their/DET", "left/ADJ", "foot/NOUN"]
    assert tokens("a man is walking")[-1] == "walk/VERB"
    assert tokens("someone does two squats")[-1] == "squat/NOUN"
    assert tokens("someone squats down")[1] == "squat/VERB"


def test_captions_name_the_side_the_clip_used():
    rng = np.random.default_rng(0)
    for text in make_captions("kick", {"side": "left", "count": 1}, rng, 3):
        assert "left" in text and "right" not in text


def test_mirrored_captions_swap_left_and_right():
    text = "a man waves with his left hand to the right"
    assert mirror_caption(text) == "a man waves with his right hand to the left"
    assert mirror_caption("walks in a clockwise circle") == "walks in a counterclockwise circle"
    assert mirror_caption("bright lefty") == "bright lefty"  # whole words only


def test_every_caption_the_corpus_writes_names_its_action_and_a_mirrored_caption_the_mirrored_action():
    for name, spec in ACTIONS.items():
        for seed in range(40):  # enough draws for every template and every parameter variant of the action
            rng = np.random.default_rng(seed)
            for text in make_captions(name, spec.sample(rng), rng, n=5):
                assert caption_action(text) == name, (name, text)
                mirrored = {"sidestep_left": "sidestep_right", "sidestep_right": "sidestep_left"}.get(name, name)
                assert caption_action(mirror_caption(text)) == mirrored, (name, mirror_caption(text))


def test_a_caption_from_elsewhere_names_no_action():
    for text in ("a person does a cartwheel.", "a man walks forward then sits down on a chair",
                 "someone runs in a zigzag", ""):
        assert caption_action(text) is None, text
    assert caption_action("  A Person Walks Forward.  ") == "walk_forward"  # case and spaces as a prompt file has them
