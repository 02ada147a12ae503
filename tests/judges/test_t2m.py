"""The published T2M evaluator: architecture in the checkpoint's layout, strict loading, the GloVe
vocabulary with its plain-data-only unpickler, and the motion/text preprocessing."""
from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.judges import t2m
from hyperlora_core.judges.t2m import (
    MAX_TEXT_LEN,
    POS_ENUMERATOR,
    T2MEvaluator,
    T2MScorer,
    WordVectorizer,
    load_plain_pickle,
    load_t2m_evaluator,
    load_t2m_scorer,
    t2m_evaluator_from_state,
)


def gru_shapes(inp: int, hid: int) -> dict[str, tuple[int, ...]]:
    out = {}
    for sfx in ("", "_reverse"):
        out |= {f"gru.weight_ih_l0{sfx}": (3 * hid, inp), f"gru.weight_hh_l0{sfx}": (3 * hid, hid),
                f"gru.bias_ih_l0{sfx}": (3 * hid,), f"gru.bias_hh_l0{sfx}": (3 * hid,)}
    return out


def head_shapes(hid: int, out: int) -> dict[str, tuple[int, ...]]:
    return {"output_net.0.weight": (hid, 2 * hid), "output_net.0.bias": (hid,), "output_net.1.weight": (hid,),
            "output_net.1.bias": (hid,), "output_net.3.weight": (out, hid), "output_net.3.bias": (out,),
            "hidden": (2, 1, hid)}


# The layout of text_mot_match/model/finest.tar, written out from text-to-motion networks/modules.py and
# networks/evaluator_wrapper.py (sizes 259 -> 512 -> 512 movements, text 300+15 -> 512, motion 512 -> 1024 -> 512).
PUBLISHED = {
    "movement_encoder": {"main.0.weight": (512, 259, 4), "main.0.bias": (512,), "main.3.weight": (512, 512, 4),
                         "main.3.bias": (512,), "out_net.weight": (512, 512), "out_net.bias": (512,)},
    "text_encoder": {"pos_emb.weight": (300, 15), "pos_emb.bias": (300,), "input_emb.weight": (512, 300),
                     "input_emb.bias": (512,), **gru_shapes(512, 512), **head_shapes(512, 512)},
    "motion_encoder": {"input_emb.weight": (1024, 512), "input_emb.bias": (1024,), **gru_shapes(1024, 1024),
                       **head_shapes(1024, 512)},
}


@pytest.fixture(scope="module")
def published_state():
    """A finest.tar-like dict with random weights in the published layout (plus the trainer's extras)."""
    g = torch.Generator().manual_seed(0)
    state = {part: {k: 0.05 * torch.randn(shape, generator=g) for k, shape in keys.items()}
             for part, keys in PUBLISHED.items()}
    state["opt_text_encoder"] = {"state": {}, "param_groups": [{"lr": 1e-4, "params": [0, 1]}]}
    state["epoch"], state["iter"] = 12, 3456
    return state


@pytest.fixture(scope="module")
def finest_tar(published_state, tmp_path_factory):
    path = tmp_path_factory.mktemp("t2m") / "finest.tar"
    torch.save(published_state, path)
    return path


def test_architecture_matches_the_published_layout():
    model = T2MEvaluator()
    for part, keys in PUBLISHED.items():
        ours = {k: tuple(v.shape) for k, v in getattr(model, part).state_dict().items()}
        assert ours == keys, part


def test_loader_reads_the_published_checkpoint_strictly(finest_tar, published_state):
    model = load_t2m_evaluator(finest_tar)
    assert not model.training
    for part in t2m.CHECKPOINT_PARTS:
        for k, v in getattr(model, part).state_dict().items():
            assert torch.equal(v, published_state[part][k]), f"{part}.{k}"


def test_a_wrong_key_is_named(published_state):
    bad = dict(published_state)
    bad["motion_encoder"] = dict(published_state["motion_encoder"])
    bad["motion_encoder"]["gru.weight_ih_l0_rev"] = bad["motion_encoder"].pop("gru.weight_ih_l0_reverse")
    with pytest.raises(InputError) as e:
        t2m_evaluator_from_state(bad, "finest.tar")
    assert "gru.weight_ih_l0_reverse" in str(e.value) and "gru.weight_ih_l0_rev " in str(e.value)
    assert "T2M motion_encoder" in str(e.value)
    missing = {k: v for k, v in published_state.items() if k != "text_encoder"}
    with pytest.raises(InputError) as e:
        t2m_evaluator_from_state(missing, "finest.tar")
    assert e.value.field == "text_encoder"


def test_unreadable_checkpoint_names_the_file(tmp_path):
    p = tmp_path / "finest.tar"
    p.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError) as e:
        load_t2m_evaluator(p)
    assert str(p) in str(e.value)


# ---------------------------------------------------------------------------------------- vocabulary

WORDS = ["unk", "sos", "eos", "a", "man", "walk", "left", "slowly"]


@pytest.fixture()
def glove_dir(tmp_path):
    d = tmp_path / "glove"
    d.mkdir()
    vectors = np.random.default_rng(0).normal(size=(len(WORDS), 300)).astype(np.float32)
    np.save(d / "our_vab_data.npy", vectors[::-1].copy())  # the index, not the list order, picks a row
    with open(d / "our_vab_words.pkl", "wb") as f:
        pickle.dump(WORDS, f)
    with open(d / "our_vab_idx.pkl", "wb") as f:
        pickle.dump({w: len(WORDS) - 1 - i for i, w in enumerate(WORDS)}, f)
    return d, vectors


def test_word_vectorizer_pos_and_vip_rules(glove_dir):
    d, vectors = glove_dir
    wv = WordVectorizer(d)
    assert len(wv) == len(WORDS)
    vec, pos = wv["man/NOUN"]
    np.testing.assert_array_equal(vec, vectors[WORDS.index("man")])
    assert pos.argmax() == POS_ENUMERATOR["NOUN"] and pos.sum() == 1
    assert wv["walk/VERB"][1].argmax() == POS_ENUMERATOR["Act_VIP"]  # motion words override the tagger
    assert wv["left/ADJ"][1].argmax() == POS_ENUMERATOR["Loc_VIP"]
    assert wv["slowly/ADV"][1].argmax() == POS_ENUMERATOR["Desc_VIP"]
    assert wv["a/WEIRD"][1].argmax() == POS_ENUMERATOR["OTHER"]
    vec, pos = wv["zebra/NOUN"]  # unknown word: unk vector, OTHER
    np.testing.assert_array_equal(vec, vectors[WORDS.index("unk")])
    assert pos.argmax() == POS_ENUMERATOR["OTHER"]

    words, pos, n = wv.encode(["a/DET", "man/NOUN", "walk/VERB"])
    assert words.shape == (MAX_TEXT_LEN + 2, 300) and pos.shape == (MAX_TEXT_LEN + 2, 15) and n == 5
    np.testing.assert_array_equal(words[0], vectors[WORDS.index("sos")])
    np.testing.assert_array_equal(words[4], vectors[WORDS.index("eos")])
    np.testing.assert_array_equal(words[5:], np.repeat(vectors[None, WORDS.index("unk")], 17, 0))
    words, _, n = wv.encode(["man/NOUN"] * 25)  # cropped to 20 tokens, then sos/eos
    assert n == MAX_TEXT_LEN + 2
    np.testing.assert_array_equal(words[-1], vectors[WORDS.index("eos")])
    with pytest.raises(InputError):
        wv["noslash"]


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_restricted_unpickler_refuses_globals(tmp_path, glove_dir):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps({"unk": _Evil(marker)}))
    with pytest.raises(InputError) as e:
        load_plain_pickle(evil)
    assert "refused global" in str(e.value) and "system" in str(e.value)
    assert not marker.exists()
    # numpy scalars are classes too: refused, never constructed
    np_pickle = tmp_path / "np.pkl"
    np_pickle.write_bytes(pickle.dumps({"unk": np.int64(0)}))
    with pytest.raises(InputError):
        load_plain_pickle(np_pickle)
    assert load_plain_pickle(glove_dir[0] / "our_vab_words.pkl") == WORDS
    # a vocabulary directory holding the evil pickle is refused by the vectorizer as well
    d = glove_dir[0]
    (d / "our_vab_idx.pkl").write_bytes(evil.read_bytes())
    with pytest.raises(InputError) as e:
        WordVectorizer(d)
    assert "our_vab_idx.pkl" in str(e.value)
    assert not marker.exists()


def test_vocabulary_without_unk_or_with_a_gap_is_refused(glove_dir):
    d, _ = glove_dir
    with open(d / "our_vab_idx.pkl", "wb") as f:
        pickle.dump({"unk": 0}, f)
    with pytest.raises(InputError) as e:
        WordVectorizer(d)
    assert e.value.field == repr("sos")
    with open(d / "our_vab_words.pkl", "wb") as f:
        pickle.dump(["sos"], f)
    with open(d / "our_vab_idx.pkl", "wb") as f:
        pickle.dump({"sos": 1}, f)
    with pytest.raises(InputError) as e:
        WordVectorizer(d)
    assert e.value.field == "unk"


# ---------------------------------------------------------------------------------------- scorer


def test_scorer_preprocesses_like_the_reference(finest_tar, glove_dir, tmp_path):
    meta = tmp_path / "meta"
    meta.mkdir()
    rng = np.random.default_rng(1)
    mean, std = rng.normal(size=263).astype(np.float32), rng.uniform(0.5, 2, size=263).astype(np.float32)
    np.save(meta / "mean.npy", mean)
    np.save(meta / "std.npy", std)
    scorer = load_t2m_scorer(finest_tar, meta, glove_dir[0])
    clips = [rng.normal(size=(n, 263)).astype(np.float32) for n in (43, 199)]
    emb = scorer.motion_embeddings(clips)
    assert emb.shape == (2, 512)
    # by hand: evaluator normalisation, cut to a multiple of 4, zero-padded to 196, contacts dropped
    x = np.zeros((1, 196, 263), np.float32)
    x[0, :40] = (clips[0][:40] - mean) / std
    with torch.no_grad():
        mov = scorer.evaluator.movement_encoder(torch.from_numpy(x[..., :259]))
        ref = scorer.evaluator.motion_encoder(mov, torch.tensor([10]))
    np.testing.assert_allclose(emb[0], ref[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(scorer.motion_embeddings(clips[1:]), emb[1:], atol=1e-5)  # batch-independent

    caps = [["a/DET", "man/NOUN", "walk/VERB", "left/ADV"], ["man/NOUN"]]
    t = scorer.text_embeddings(caps)
    assert t.shape == (2, 512)
    np.testing.assert_allclose(scorer.text_embeddings(caps[::-1]), t[::-1], atol=1e-5)
    with pytest.raises(InputError):
        T2MScorer(scorer.evaluator, mean, np.zeros(263), scorer.vectorizer)
    with pytest.raises(InputError) as e:
        load_t2m_scorer(finest_tar, tmp_path / "nowhere", glove_dir[0])
    assert "mean.npy" in str(e.value)
