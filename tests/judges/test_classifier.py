"""SMooDi's style classifier: shapes, SMooDi checkpoint layout, predict, save/load, training on the corpus."""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from hyperlora_core.errors import InputError
from hyperlora_core.judges.classifier import (StyleClassifier, StyleClassifierConfig, TrainedStyleClassifier,
                                              load_classifier, save_classifier)
from hyperlora_core.judges.smoodi import SMOODI_UNUSED_KEYS, load_smoodi_classifier, smoodi_state_dict
from hyperlora_core.eval.classifier_train import split_clip_ids, train_style_classifier


@pytest.fixture(autouse=True)
def one_thread():
    # the machine's other core is busy; two contending threads are 4x slower than one here
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def smoodi_layout(c: int, layers: int = 6, w: int = 256, ff: int = 1024) -> dict[str, tuple[int, ...]]:
    """Key -> shape of ``StyleClassification(nclasses=c).state_dict()``, written out from SMooDi's
    ``mld_style_encoder.py`` and ``cross_attention.py`` (independently of our own inverse mapping)."""
    shapes = {"skel_embedding.weight": (w, 263), "skel_embedding.bias": (w,), "global_motion_token": (2, w),
              "query_pos.pe": (500, 1, w), "mem_pos.pe": (500, 1, w)}
    for i in range(layers):
        p = f"encoder.layers.{i}."
        shapes.update({p + "self_attn.in_proj_weight": (3 * w, w), p + "self_attn.in_proj_bias": (3 * w,),
                       p + "self_attn.out_proj.weight": (w, w), p + "self_attn.out_proj.bias": (w,),
                       p + "linear1.weight": (ff, w), p + "linear1.bias": (ff,),
                       p + "linear2.weight": (w, ff), p + "linear2.bias": (w,),
                       p + "norm1.weight": (w,), p + "norm1.bias": (w,), p + "norm2.weight": (w,), p + "norm2.bias": (w,)})
    shapes.update({"encoder.norm.weight": (w,), "encoder.norm.bias": (w,),
                   "classification_layers.1.weight": (c, w, 5), "classification_layers.1.bias": (c,),
                   "classifier.weight": (c, w), "classifier.bias": (c,)})
    return shapes


def random_state(c: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(s, generator=g) * 0.1 for k, s in smoodi_layout(c).items()}


def smoodi_forward(sd: dict[str, torch.Tensor], x: torch.Tensor, lengths: list[int], heads: int = 4) -> torch.Tensor:
    """SMooDi's ``StyleClassification.forward(stage="Classification")`` re-written functionally:
    sequence-first, post-norm layers (``forward_post``), final encoder norm, classifier on token 0."""
    b, t, _ = x.shape
    w = sd["skel_embedding.weight"].shape[0]
    mask = torch.arange(t)[None, :] < torch.tensor(lengths)[:, None]
    h = F.linear(x, sd["skel_embedding.weight"], sd["skel_embedding.bias"]).permute(1, 0, 2)
    seq = torch.cat([sd["global_motion_token"][:, None].expand(-1, b, -1), h], 0)
    seq = seq + sd["query_pos.pe"][: t + 2]
    pad = ~torch.cat([torch.ones(b, 2, dtype=torch.bool), mask], 1)
    i = 0
    while f"encoder.layers.{i}.linear1.weight" in sd:
        p = f"encoder.layers.{i}."
        attn = torch.nn.MultiheadAttention(w, heads)
        attn.load_state_dict({k[len(p) + 10:]: v for k, v in sd.items() if k.startswith(p + "self_attn.")})
        attn.eval()
        seq = F.layer_norm(seq + attn(seq, seq, seq, key_padding_mask=pad)[0], (w,),
                           sd[p + "norm1.weight"], sd[p + "norm1.bias"])
        ff = F.linear(F.gelu(F.linear(seq, sd[p + "linear1.weight"], sd[p + "linear1.bias"])),
                      sd[p + "linear2.weight"], sd[p + "linear2.bias"])
        seq = F.layer_norm(seq + ff, (w,), sd[p + "norm2.weight"], sd[p + "norm2.bias"])
        i += 1
    seq = F.layer_norm(seq, (w,), sd["encoder.norm.weight"], sd["encoder.norm.bias"])
    return F.linear(seq[0], sd["classifier.weight"], sd["classifier.bias"])


def test_full_size_config_has_smoodi_shapes():
    model = StyleClassifier(StyleClassifierConfig())
    n_params = sum(p.numel() for p in model.parameters())
    print(f"full-size style classifier: {n_params} parameters")
    assert n_params == 4_960_868  # 67,584 embed + 512 tokens + 128,000 positions + 6 x 789,760 + 512 + 25,700
    assert len(model.encoder.layers) == 6
    layer = model.encoder.layers[0]
    assert layer.self_attn.num_heads == 4 and layer.linear1.out_features == 1024 and not layer.norm_first
    assert tuple(model.global_tokens.shape) == (2, 256) and tuple(model.frame_embed.weight.shape) == (256, 263)
    ours = {k: tuple(v.shape) for k, v in smoodi_state_dict(model).items()}
    assert ours == smoodi_layout(100)


def test_smoodi_checkpoint_loads_and_matches_their_forward(tmp_path):
    sd = random_state(47)
    torch.save(sd, tmp_path / "style_classifier.pt")
    model = load_smoodi_classifier(tmp_path / "style_classifier.pt", num_classes=None)
    assert model.cfg.num_classes == 47 and not model.training
    x = torch.randn(3, 30, 263)
    lengths = [30, 17, 5]
    mask = torch.arange(30)[None, :] < torch.tensor(lengths)[:, None]
    with torch.no_grad():
        torch.testing.assert_close(model(x, mask), smoodi_forward(sd, x, lengths), atol=1e-4, rtol=1e-4)
    back = smoodi_state_dict(model)
    for k, v in sd.items():
        if k not in SMOODI_UNUSED_KEYS:
            torch.testing.assert_close(back[k], v)


def test_smoodi_loader_names_the_bad_key(tmp_path):
    sd = random_state(100)
    path = tmp_path / "c.pt"
    del sd["encoder.layers.3.linear2.bias"]
    torch.save(sd, path)
    with pytest.raises(InputError, match=r"encoder\.layers\.3\.linear2\.bias"):
        load_smoodi_classifier(path)
    sd = random_state(100)
    sd["classifier.weight"] = torch.zeros(100, 128)
    torch.save(sd, path)
    with pytest.raises(InputError, match=r"classifier\.weight expected \(100, 256\) found \(100, 128\)"):
        load_smoodi_classifier(path)
    sd = random_state(100)
    sd["extra_head.weight"] = torch.zeros(3)
    torch.save(sd, path)
    with pytest.raises(InputError, match="unexpected key.*extra_head.weight"):
        load_smoodi_classifier(path)
    torch.save(random_state(100), path)
    with pytest.raises(InputError, match=r"classifier\.bias expected \(47\) found \(100\)"):
        load_smoodi_classifier(path, num_classes=47)
    with pytest.raises(InputError, match="not found"):
        load_smoodi_classifier(tmp_path / "none.pt")


def small_model(max_frames: int = 32, seed: int = 0, position: str = "learned") -> StyleClassifier:
    torch.manual_seed(seed)
    cfg = dataclasses.replace(StyleClassifierConfig.small(5), max_frames=max_frames, pos_len=max_frames + 2,
                              position=position)
    return StyleClassifier(cfg).eval()


@pytest.mark.parametrize("position", ["learned", "sinusoid"])
def test_padding_is_masked_out(position):
    model = small_model(position=position)
    assert ("pos_embed" in model.state_dict()) == (position == "learned")
    x = torch.randn(1, 20, 263)
    padded = torch.cat([x, torch.randn(1, 12, 263) * 50], 1)
    mask = torch.arange(32)[None] < 20
    with torch.no_grad():
        torch.testing.assert_close(model(padded, mask), model(x), atol=1e-5, rtol=1e-5)


def test_predict_averages_windows_of_long_clips():
    model = small_model(max_frames=32)
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=263).astype(np.float32), rng.uniform(0.5, 2, 263).astype(np.float32)
    long_clip, short_clip = rng.normal(size=(70, 263)), rng.normal(size=(10, 263))
    probs = model.predict([long_clip, short_clip], mean, std)
    assert probs.shape == (2, 5)
    np.testing.assert_allclose(probs.sum(1), 1.0, atol=1e-5)
    norm = torch.from_numpy(((long_clip - mean) / std).astype(np.float32))
    with torch.no_grad():  # windows 0:32, 32:64 and the end-aligned 38:70
        manual = torch.stack([torch.softmax(model(norm[None, s:s + 32]), -1)[0] for s in (0, 32, 38)]).mean(0)
    np.testing.assert_allclose(probs[0], manual.numpy(), atol=1e-5)
    with pytest.raises(InputError, match=r"features_list\[1\]"):
        model.predict([long_clip, np.zeros((5, 12))], mean, std)


def test_save_load_roundtrip_and_tamper(tmp_path):
    model = small_model()
    clf = TrainedStyleClassifier(model, np.zeros(263, np.float32), np.ones(263, np.float32), list("abcde"))
    save_classifier(clf, tmp_path, "clf")
    back = load_classifier(tmp_path, "clf")
    assert back.classes == list("abcde") and back.model.cfg == model.cfg
    clip = np.random.default_rng(1).normal(size=(40, 263))
    np.testing.assert_allclose(back.predict([clip]), clf.predict([clip]), atol=1e-6)
    raw = bytearray((tmp_path / "clf.safetensors").read_bytes())
    raw[-1] ^= 0xFF
    (tmp_path / "clf.safetensors").write_bytes(bytes(raw))
    with pytest.raises(InputError, match="hash"):
        load_classifier(tmp_path, "clf")


def test_split_is_deterministic_grouped_and_keeps_a_clip_per_style():
    ids = {f"S{s}": [f"{s:02d}{k:04d}" for k in range(2)] + [f"M{s:02d}{k:04d}" for k in range(2)] for s in range(40)}
    train, held = split_clip_ids(ids, 0.3)
    assert (train, held) == split_clip_ids(ids, 0.3)
    assert not {i.lstrip("M") for i in held} & {i.lstrip("M") for i in train}  # mirrors on the same side
    for clips in ids.values():
        assert any(i in train for i in clips)
    assert 0.15 < len(held) / 160 < 0.45  # 30 % of the clips in expectation
    assert split_clip_ids(ids, 0.0)[1] == []


def test_classifier_learns_corpus_styles_and_resumes(tiny_corpus, tmp_path):
    # windows of 40..64 frames instead of 40..196 keep this at a few seconds on one core
    cfg = dataclasses.replace(StyleClassifierConfig.small(1), max_frames=64, pos_len=80)
    started = time.perf_counter()
    clf, rep = train_style_classifier(tiny_corpus / "100style", cfg, steps=150, lr=1e-3, seed=0, run_dir=tmp_path,
                                      holdout=0.3, log=lambda s: None, batch_size=16)
    seconds = time.perf_counter() - started
    print(f"style classifier: {rep['n_train']} train / {rep['n_heldout']} held-out clips, "
          f"train {rep['train_acc']:.3f}, held-out top1 {rep['heldout_top1']:.3f} top3 {rep['heldout_top3']:.3f} "
          f"top5 {rep['heldout_top5']:.3f} (chance {rep['chance']:.3f}), {seconds:.1f} s")
    assert len(rep["classes"]) == 27 and clf.model.cfg.num_classes == 27
    assert 0 < rep["n_heldout"] < 27  # some styles give up one of their two clips
    assert rep["heldout_top1"] >= 10 * rep["chance"] and rep["heldout_top5"] >= 0.7
    assert rep["train_acc"] >= 0.9
    back = load_classifier(tmp_path)
    assert back.classes == rep["classes"]
    logs: list[str] = []
    _, again = train_style_classifier(tiny_corpus / "100style", cfg, steps=150, lr=1e-3, seed=0, run_dir=tmp_path,
                                      holdout=0.3, log=logs.append, batch_size=16)
    assert any("nothing to do" in line for line in logs) and again["heldout_top1"] == rep["heldout_top1"]


def test_config_rejects_bad_values_by_field():
    with pytest.raises(InputError, match="field width"):
        StyleClassifierConfig(width=250)
    with pytest.raises(InputError, match="field pos_len"):
        StyleClassifierConfig(pos_len=100)
    with pytest.raises(InputError, match="unknown config keys"):
        StyleClassifierConfig.from_dict({"num_classes": 3, "heads": 4})
    cfg = StyleClassifierConfig.small(7)
    assert StyleClassifierConfig.from_dict(cfg.to_dict()) == cfg


def test_saved_classifier_files_keep_their_layout(tmp_path):
    import json

    clf = TrainedStyleClassifier(small_model(), np.zeros(263, np.float32), np.ones(263, np.float32), list("abcde"))
    digest = save_classifier(clf, tmp_path, "clf")
    text = (tmp_path / "clf.json").read_text(encoding="utf-8")
    meta = json.loads(text)
    assert meta == {"kind": "style_classifier", "config": clf.model.cfg.to_dict(), "classes": list("abcde"),
                    "sha256": digest, "format": 1}
    assert text == json.dumps(meta, indent=2, sort_keys=True) + "\n"
    meta["kind"] = "text-motion-evaluator"
    (tmp_path / "clf.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="wrong model kind") as e:
        load_classifier(tmp_path, "clf")
    assert (e.value.field, e.value.expected, e.value.found) == ("kind", "'style_classifier'", "'text-motion-evaluator'")
    (tmp_path / "clf.json").unlink()
    with pytest.raises(InputError, match="classifier file not found; expected a file written by save_classifier"):
        load_classifier(tmp_path, "clf")
