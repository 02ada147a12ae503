"""Our text–motion evaluator: masking/padding, determinism, config checks, retrieval metrics, a short
training run on the tiny embedded corpus, save/load."""
from __future__ import annotations

import json
import os
import zlib

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.judges.evaluator import (
    EvaluatorConfig,
    MotionTextScorer,
    TextMotionEvaluator,
    clip_length,
    pad_motions,
)
from hyperlora_core.eval.evaluator_train import retrieval_metrics, train_evaluator

TEXT_DIM = 24
SMALL = EvaluatorConfig(text_dim=TEXT_DIM, width=16, embed_dim=8, dropout=0.0)


class WordHashEncoder:
    """A deterministic stand-in text encoder: one fixed random vector per word, plus a start token."""

    name = "word-hash"
    dim = TEXT_DIM
    max_tokens = 16

    def encode(self, texts):
        tokens = torch.zeros(len(texts), self.max_tokens, self.dim)
        mask = torch.zeros(len(texts), self.max_tokens, dtype=torch.bool)
        for i, text in enumerate(texts):
            words = ["<s>", *text.lower().split()][: self.max_tokens]
            for j, w in enumerate(words):
                g = torch.Generator().manual_seed(zlib.crc32(w.encode()))
                tokens[i, j] = torch.randn(self.dim, generator=g)
            mask[i, : len(words)] = True
        return tokens, mask


def small_model(seed: int = 0) -> TextMotionEvaluator:
    torch.manual_seed(seed)
    return TextMotionEvaluator(SMALL).eval()


def small_scorer(seed: int = 0) -> MotionTextScorer:
    rng = np.random.default_rng(seed)
    return MotionTextScorer(small_model(seed), rng.normal(size=263), rng.uniform(0.5, 2.0, size=263),
                            WordHashEncoder())


# ------------------------------------------------------------------------------------------- config


def test_config_checks_and_round_trip():
    with pytest.raises(InputError) as e:
        EvaluatorConfig(width=0)
    assert e.value.field == "width"
    with pytest.raises(InputError) as e:
        EvaluatorConfig(temperature=0.0)
    assert e.value.field == "temperature"
    with pytest.raises(InputError) as e:
        EvaluatorConfig.from_dict({"width": 8, "depth": 3})
    assert e.value.field == "depth"
    assert EvaluatorConfig.from_dict(SMALL.to_dict()) == SMALL
    full = EvaluatorConfig.full()
    assert (full.width, full.embed_dim, full.text_dim) == (512, 512, 384)


def test_clip_length_cuts_to_196_and_a_multiple_of_4():
    assert [clip_length(t) for t in (199, 196, 170, 43, 40, 250)] == [196, 196, 168, 40, 40, 196]
    x, lengths = pad_motions([np.zeros((43, 263)), np.ones((199, 263))], SMALL)
    assert x.shape == (2, 196, 263) and lengths.tolist() == [40, 196]
    with pytest.raises(InputError) as e:
        pad_motions([np.zeros((40, 263)), np.zeros((3, 263))], SMALL)
    assert e.value.field == "[1]" and "too short" in e.value.problem
    with pytest.raises(InputError) as e:
        pad_motions([np.zeros((40, 251))], SMALL)
    assert e.value.field == "[0]"


# ------------------------------------------------------------------------------------------ masking


def test_motion_padding_never_changes_an_embedding():
    model = small_model()
    g = torch.Generator().manual_seed(1)
    a, b = torch.randn(36, 263, generator=g), torch.randn(20, 263, generator=g)
    alone_a = model.embed_motion(a[None], [36])
    alone_b = model.embed_motion(b[None], [20])
    # garbage (not zeros) past each clip, and a padded length that is not a multiple of 4
    batch = 100.0 * torch.randn(2, 61, 263, generator=g)
    batch[0, :36], batch[1, :20] = a, b
    both = model.embed_motion(batch, [36, 20])
    torch.testing.assert_close(both[0], alone_a[0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(both[1], alone_b[0], atol=1e-5, rtol=1e-5)
    assert torch.allclose(both.norm(dim=1), torch.ones(2), atol=1e-5)
    with pytest.raises(InputError) as e:
        model.embed_motion(batch, [36, 22])  # not a multiple of 4
    assert e.value.field == "lengths"


def test_text_masking_ignores_padded_tokens():
    model = small_model()
    g = torch.Generator().manual_seed(2)
    real = torch.randn(1, 5, TEXT_DIM, generator=g)
    padded = 50.0 * torch.randn(1, 12, TEXT_DIM, generator=g)
    padded[:, :5] = real
    mask = torch.zeros(1, 12, dtype=torch.bool)
    mask[:, :5] = True
    alone = model.embed_text(real, torch.ones(1, 5, dtype=torch.bool))
    torch.testing.assert_close(model.embed_text(padded, mask), alone, atol=1e-5, rtol=1e-5)
    with pytest.raises(InputError) as e:
        model.embed_text(padded, torch.zeros(1, 12, dtype=torch.bool))
    assert e.value.field == "mask"


def test_scorer_embeddings_are_deterministic_and_order_free():
    scorer = small_scorer()
    rng = np.random.default_rng(3)
    clips = [rng.normal(size=(n, 263)).astype(np.float32) for n in (40, 77, 210)]
    first = scorer.motion_embeddings(clips)
    assert first.shape == (3, 8) and first.dtype == np.float32
    np.testing.assert_array_equal(first, scorer.motion_embeddings(clips))
    np.testing.assert_allclose(scorer.motion_embeddings(clips[::-1]), first[::-1], atol=1e-6)
    # a rebuilt model from the same seed gives the same numbers; frames past 196 are never read
    np.testing.assert_array_equal(small_scorer().motion_embeddings(clips), first)
    np.testing.assert_allclose(scorer.motion_embeddings([clips[2][:196]]), first[2:], atol=1e-6)
    texts = ["a person walks forward", "someone jumps", "a person walks forward"]
    t = scorer.text_embeddings(texts)
    np.testing.assert_array_equal(t, scorer.text_embeddings(texts))
    np.testing.assert_allclose(t[0], t[2], atol=1e-6)
    with pytest.raises(InputError):
        MotionTextScorer(small_model(), np.zeros(263), np.zeros(263), WordHashEncoder())  # std 0


# ------------------------------------------------------------------------------------------ metrics


def test_retrieval_metrics_the_t2m_way():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(70, 16))
    perfect = retrieval_metrics(e, e)
    assert perfect["r_precision_top1"] == 1.0 and perfect["mm_dist"] == pytest.approx(0.0, abs=1e-6)
    assert perfect["n_batches"] == 2 and perfect["pairs_used"] == 64 and "note" not in perfect  # last 6 dropped
    rand = retrieval_metrics(rng.normal(size=(3200, 16)), rng.normal(size=(3200, 16)))
    assert rand["r_precision_top3"] == pytest.approx(3 / 32, abs=0.03)
    few = retrieval_metrics(e[:7], e[:7] + 0.01)
    assert few["batch_size"] == 7 and "only 7 pairs" in few["note"] and few["chance_top3"] == pytest.approx(3 / 7)


# ------------------------------------------------------------------------------------------ training


@pytest.fixture(scope="module")
def minilm():
    from hyperlora_core.models.text import TextEncoderConfig, load_text_encoder

    return load_text_encoder(TextEncoderConfig(max_tokens=32))  # a dependency: a broken install fails, never skips


@pytest.fixture()
def one_thread():
    """One torch thread (a training job shares these two cores), restored afterwards."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def test_train_on_tiny_corpus_beats_chance_saves_loads_and_resumes(tiny_corpus, tmp_path, minilm, one_thread):
    root = tiny_corpus / "humanml3d"
    cfg = EvaluatorConfig(width=64, embed_dim=64, dropout=0.0)
    lines: list[str] = []
    # 100 steps, then a second call that resumes from the checkpoint and goes on to 150
    _, first = train_evaluator(root, cfg, steps=100, lr=2e-3, seed=0, run_dir=tmp_path / "run",
                               log=lines.append, text_encoder=minilm)
    assert first["steps"] == 100
    scorer, report = train_evaluator(root, cfg, steps=150, lr=2e-3, seed=0, run_dir=tmp_path / "run",
                                     log=lines.append, text_encoder=minilm)
    assert any("resuming from step 100" in line for line in lines)
    train = report["train"]
    assert report["steps"] == 150 and np.isfinite(report["train_loss"])
    assert train["batch_size"] == 32 and train["r_precision_top3"] > 0.5  # chance is 3/32
    assert report["test"]["n_pairs"] == 7 and "only 7 pairs" in report["test"]["note"]
    assert 0.0 <= report["test"]["r_precision_top3"] <= 1.0 and report["test"]["mm_dist"] > 0

    loaded = MotionTextScorer.load(tmp_path / "run", text_encoder=minilm)
    clips = [np.load(root / "new_joint_vecs" / name) for name in sorted(os.listdir(root / "new_joint_vecs"))[:3]]
    np.testing.assert_array_equal(loaded.motion_embeddings(clips), scorer.motion_embeddings(clips))
    jump = ["a person jumps"]
    np.testing.assert_array_equal(loaded.text_embeddings(jump), scorer.text_embeddings(jump))

    # a third call finds nothing left to train: same weights, same report
    _, report2 = train_evaluator(root, cfg, steps=150, lr=2e-3, seed=0, run_dir=tmp_path / "run",
                                log=lines.append, text_encoder=minilm)
    assert any("already trained" in line for line in lines)
    assert report2["sha256"] == report["sha256"] and report2["train"] == report["train"]

    # no text encoder recorded (one was passed in) -> loading without one says so
    with pytest.raises(InputError) as e:
        MotionTextScorer.load(tmp_path / "run")
    assert e.value.field == "text_encoder.config"
    # a changed weights file is refused by its hash
    meta = json.loads((tmp_path / "run" / "evaluator.json").read_text())
    meta["sha256"] = "0" * 64
    (tmp_path / "run" / "evaluator.json").write_text(json.dumps(meta))
    with pytest.raises(InputError) as e:
        MotionTextScorer.load(tmp_path / "run", text_encoder=minilm)
    assert e.value.field == "sha256"


def test_recorded_text_config_rebuilds_the_encoder(tmp_path, minilm):
    from hyperlora_core.models.text import TextEncoderConfig

    torch.manual_seed(0)
    model = TextMotionEvaluator(EvaluatorConfig(width=16, embed_dim=8))
    scorer = MotionTextScorer(model, np.zeros(263), np.ones(263), minilm, text_config=TextEncoderConfig(max_tokens=32))
    scorer.save(tmp_path)
    loaded = MotionTextScorer.load(tmp_path)
    assert loaded.text_encoder.name == minilm.name and loaded.text_encoder.max_tokens == 32
    np.testing.assert_allclose(loaded.text_embeddings(["he waves"]), scorer.text_embeddings(["he waves"]), atol=1e-6)
    with pytest.raises(InputError) as e:
        MotionTextScorer.load(tmp_path, text_encoder=type("Other", (WordHashEncoder,), {"dim": 384})())
    assert e.value.field == "text_encoder.name"


def test_saved_evaluator_files_keep_their_layout(tmp_path):
    scorer = small_scorer()
    digest = scorer.save(tmp_path)
    text = (tmp_path / "evaluator.json").read_text(encoding="utf-8")
    meta = json.loads(text)
    assert meta == {"kind": "text-motion-evaluator", "format": 1, "config": SMALL.to_dict(), "sha256": digest,
                    "text_encoder": {"name": "word-hash", "dim": TEXT_DIM, "config": None}}
    assert text == json.dumps(meta, indent=2, sort_keys=True) + "\n"
    meta["kind"] = "style_classifier"
    (tmp_path / "evaluator.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="not a text-motion evaluator") as e:
        MotionTextScorer.load(tmp_path, text_encoder=WordHashEncoder())
    assert (e.value.field, e.value.expected, e.value.found) == ("kind", "'text-motion-evaluator'", "'style_classifier'")
    (tmp_path / "evaluator.safetensors").unlink()
    with pytest.raises(InputError, match="evaluator file not found; expected a file written by MotionTextScorer.save"):
        MotionTextScorer.load(tmp_path, text_encoder=WordHashEncoder())
