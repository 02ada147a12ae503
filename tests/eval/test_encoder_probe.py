"""The encoder probe reads a style back from the embedding by a read-out fitted on other styles: an embedding that
is the statistics themselves gives every held-out style back whole, one that ignores the clip gives none of it."""
from __future__ import annotations

import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.eval.encoder_probe import encoder_probe, encoder_probe_markdown
from hyperlora_core.motion.recover import features_to_joints
from hyperlora_core.motion.style_stats import style_statistics

ALL_CONTENTS = ("FW", "BW", "FR", "BR", "SW", "SR", "ID", "TR1")
HELD = ("Crouched", "LeanRight")


def _stats_embed(clips):
    return np.array([list(style_statistics(features_to_joints(c)).values()) for c in clips])


def test_an_embedding_that_holds_the_statistics_gives_the_held_out_styles_back_whole(tiny_corpus):
    report = encoder_probe(_stats_embed, tiny_corpus / "100style", HELD, contents=ALL_CONTENTS, ridge=1e-8)
    rows = {r["style"]: r for r in report["rows"]}
    assert report["held_out"] == sorted(HELD) and "Neutral" in report["fitted"] and "Crouched" not in report["fitted"]
    assert rows["Crouched"]["held_out"] and not rows["ArmsAboveHead"]["held_out"]
    assert "pelvis_height" in rows["Crouched"]["ratio"] and "trunk_lean" in rows["LeanRight"]["ratio"]
    for style in HELD:
        for value in rows[style]["ratio"].values():
            assert value == pytest.approx(1.0, abs=1e-3)
    assert report["held_out_median_ratio"] == pytest.approx(1.0, abs=1e-3)
    md = encoder_probe_markdown(report)
    assert report["held_out_share_in_band"] == 1.0
    assert "| Crouched (held out) | 2 |" in md and "their median ratio +1.00, 100 % of their cells within 0.5-1.5" in md


def test_an_embedding_blind_to_the_clip_reads_every_style_as_neutral(tiny_corpus):
    blind = encoder_probe(lambda clips: np.ones((len(clips), 4)), tiny_corpus / "100style", HELD,
                          contents=ALL_CONTENTS)
    for row in blind["rows"]:
        assert all(abs(v) < 1e-9 for v in row["ratio"].values()), row
    assert blind["held_out_median_ratio"] == pytest.approx(0.0, abs=1e-9) and blind["held_out_share_in_band"] == 0.0


def test_neutral_cannot_be_held_out_and_a_missing_style_is_named(tiny_corpus):
    with pytest.raises(InputError, match="so it cannot hold it out; field held_out; expected styles other than Neutral; found Neutral$"):
        encoder_probe(_stats_embed, tiny_corpus / "100style", ["Neutral"], contents=ALL_CONTENTS)
    with pytest.raises(InputError, match="NoSuchStyle"):
        encoder_probe(_stats_embed, tiny_corpus / "100style", ["NoSuchStyle"], contents=ALL_CONTENTS)
