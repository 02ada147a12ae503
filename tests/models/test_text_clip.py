"""CLIPTextEncoder on a tiny random CLIP built offline (tokenizer from a hand-written byte-level BPE vocab)."""
from __future__ import annotations

import json
import os
import shutil

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.text import (
    CachedTextEncoder,
    CLIPTextEncoder,
    TextEncoder,
    TextEncoderConfig,
    load_text_encoder,
    minilm_model_dir,
)

import transformers  # noqa: E402  (a project dependency: missing means a broken install, never a skip)

HIDDEN = 32
MERGES = ["w a", "wa l", "wal k</w>", "p e", "pe r", "per s", "pers o", "perso n</w>"]


def _byte_chars() -> list[str]:
    """GPT-2/CLIP byte-to-unicode alphabet: 256 printable stand-ins for the 256 byte values."""
    bs = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1)) + list(range(ord("®"), ord("ÿ") + 1))
    cs, n = bs[:], 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return [chr(c) for c in cs]


def _tokenizer(tmp):
    chars = _byte_chars()
    vocab: dict[str, int] = {}
    for c in chars:
        vocab[c] = len(vocab)
    for c in chars:
        vocab[c + "</w>"] = len(vocab)
    for m in MERGES:
        vocab[m.replace(" ", "")] = len(vocab)
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    src = tmp / "tok-src"
    src.mkdir()
    (src / "vocab.json").write_text(json.dumps(vocab), encoding="utf-8")
    (src / "merges.txt").write_text("#version: 0.2\n" + "\n".join(MERGES) + "\n", encoding="utf-8")
    return transformers.CLIPTokenizer.from_pretrained(str(src)), vocab


def _text_config(vocab):
    return transformers.CLIPTextConfig(
        vocab_size=len(vocab), hidden_size=HIDDEN, intermediate_size=64, num_hidden_layers=2,
        num_attention_heads=4, max_position_embeddings=77, bos_token_id=vocab["<|startoftext|>"],
        eos_token_id=vocab["<|endoftext|>"], pad_token_id=vocab["<|endoftext|>"])


@pytest.fixture(scope="module")
def clip_dirs(tmp_path_factory):
    """(text_dir, full_dir, text_model): a CLIPTextModel dir and a full CLIPModel dir, both tiny and random."""
    tmp = tmp_path_factory.mktemp("clip")
    tok, vocab = _tokenizer(tmp)
    torch.manual_seed(0)
    text = transformers.CLIPTextModel(_text_config(vocab)).eval()
    text_dir = tmp / "clip-text"
    text.save_pretrained(str(text_dir))
    tok.save_pretrained(str(text_dir))
    torch.manual_seed(1)
    full = transformers.CLIPModel(transformers.CLIPConfig(
        text_config=_text_config(vocab).to_dict(),
        vision_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=4,
                           image_size=32, patch_size=16),
        projection_dim=16)).eval()
    full_dir = tmp / "clip-full"
    full.save_pretrained(str(full_dir))
    tok.save_pretrained(str(full_dir))
    return text_dir, full_dir, text, full


def _salad_reference(model, tokenizer, texts, max_tokens=77):
    """What SALAD's FrozenCLIPTextEncoder computes: pad to max_length, text_model(input_ids).last_hidden_state."""
    enc = tokenizer(texts, padding="max_length", truncation=True, max_length=max_tokens, return_tensors="pt")
    with torch.no_grad():
        h = model(input_ids=enc["input_ids"]).last_hidden_state
    m = enc["attention_mask"].bool()
    return h * m.unsqueeze(-1), m


def test_clip_round_trip_text_model(clip_dirs):
    text_dir, _, text, _ = clip_dirs
    enc = CLIPTextEncoder(text_dir)
    assert isinstance(enc, TextEncoder)
    assert (enc.dim, enc.max_tokens) == (HIDDEN, 77)
    prompts = ["a person walk", "", "person walks forward, then stops!"]
    tokens, mask = enc.encode(prompts)
    assert tokens.shape == (3, 77, HIDDEN) and tokens.dtype == torch.float32 and mask.dtype == torch.bool
    # "a person walk" -> <start> a</w> person</w> walk</w> <end>; "" -> <start> <end>
    assert mask.sum(1).tolist()[:2] == [5, 2]
    ref, mref = _salad_reference(text, enc._tokenizer, prompts)
    assert torch.equal(mask, mref)
    torch.testing.assert_close(tokens, ref, atol=1e-5, rtol=1e-5)
    t2, m2 = enc.encode(prompts)
    assert torch.equal(t2, tokens) and torch.equal(m2, mask)


def test_clip_full_model_dir_reads_text_tower(clip_dirs):
    text_dir, full_dir, _, full = clip_dirs
    enc = CLIPTextEncoder(full_dir)
    assert enc.dim == HIDDEN
    tokens, mask = enc.encode(["a person walk", ""])
    ref, mref = _salad_reference(full.text_model, enc._tokenizer, ["a person walk", ""])
    assert torch.equal(mask, mref)
    torch.testing.assert_close(tokens, ref, atol=1e-5, rtol=1e-5)
    assert enc.weights_id != CLIPTextEncoder(text_dir).weights_id


def test_clip_truncation(clip_dirs):
    enc = CLIPTextEncoder(clip_dirs[0], max_tokens=10)
    tokens, mask = enc.encode(["walk " * 50, "walk"])
    assert tokens.shape == (2, 10, HIDDEN) and mask[0].all() and mask[1].sum() == 3
    ids = enc._tokenizer(["walk " * 50], truncation=True, max_length=10)["input_ids"][0]
    assert len(ids) == 10 and ids[-1] == enc._tokenizer.eos_token_id
    with pytest.raises(InputError, match="max_tokens"):
        CLIPTextEncoder(clip_dirs[0], max_tokens=78)


def test_clip_through_factory_and_disk_cache(clip_dirs, tmp_path):
    text_dir, full_dir, _, _ = clip_dirs
    cache = tmp_path / "cache"
    a = load_text_encoder(TextEncoderConfig(kind="clip", path=str(text_dir), cache_dir=str(cache), dim=HIDDEN))
    b = load_text_encoder(TextEncoderConfig(kind="clip", path=str(full_dir), cache_dir=str(cache)))
    ta, _ = a.encode(["a person walk"])
    tb, _ = b.encode(["a person walk"])
    # same name, same prompt, different weights: different cache entries, no cross-talk
    assert b.cache_info()["misses"] == 1 and not torch.equal(ta, tb)
    assert len(list(cache.rglob("*.safetensors"))) == 2
    again = CachedTextEncoder(CLIPTextEncoder(text_dir), cache_dir=cache)
    tc, _ = again.encode(["a person walk"])
    assert again.cache_info()["disk_hits"] == 1 and torch.equal(tc, ta)
    with pytest.raises(InputError, match="expected 512"):
        load_text_encoder(TextEncoderConfig(kind="clip", path=str(text_dir), dim=512))


# ---------------------------------------------------------------------------------------------- errors


def _copy(src, dst, drop=()):
    shutil.copytree(src, dst)
    for name in drop:
        (dst / name).unlink()
    return dst


def test_clip_missing_path(tmp_path):
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(tmp_path / "no-such-clip")
    msg = str(e.value)
    assert str(tmp_path / "no-such-clip") in msg and "does not exist" in msg and "config.json" in msg


def test_clip_path_is_a_file(tmp_path):
    f = tmp_path / "clip.bin"
    f.write_bytes(b"x")
    with pytest.raises(InputError, match="not a directory"):
        CLIPTextEncoder(f)


def test_clip_empty_dir_and_missing_config(tmp_path, clip_dirs):
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(tmp_path)
    assert "config.json" in str(e.value) and "empty directory" in str(e.value)
    d = _copy(clip_dirs[0], tmp_path / "noconfig", drop=["config.json"])
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(d)
    assert str(d) in str(e.value) and "model.safetensors" in str(e.value)  # lists what it found


def test_clip_other_model_type():
    # the packaged MiniLM is a real, complete model directory -- of the wrong kind
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(minilm_model_dir())
    msg = str(e.value)
    assert "not a CLIP model" in msg and "'bert'" in msg and "'clip'" in msg


def test_clip_missing_weights_or_tokenizer(tmp_path, clip_dirs):
    d = _copy(clip_dirs[0], tmp_path / "noweights", drop=["model.safetensors"])
    with pytest.raises(InputError, match="weights missing"):
        CLIPTextEncoder(d)
    tok_files = [p.name for p in clip_dirs[0].iterdir() if p.name.startswith(("tokenizer.json", "vocab", "merges"))]
    d = _copy(clip_dirs[0], tmp_path / "notok", drop=tok_files)
    with pytest.raises(InputError, match="tokenizer files missing"):
        CLIPTextEncoder(d)


def test_clip_bad_config_and_corrupt_weights(tmp_path, clip_dirs):
    d = _copy(clip_dirs[0], tmp_path / "badjson")
    (d / "config.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(InputError, match="unreadable config.json"):
        CLIPTextEncoder(d)
    d = _copy(clip_dirs[0], tmp_path / "corrupt")
    (d / "model.safetensors").write_bytes(b"\0" * 64)
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(d)
    assert "could not load the CLIP text model" in str(e.value) and str(d) in str(e.value)


def test_clip_incomplete_weights_are_rejected_not_random(tmp_path, clip_dirs):
    from safetensors.torch import load_file, save_file

    d = _copy(clip_dirs[0], tmp_path / "partial")
    sd = load_file(str(d / "model.safetensors"))
    dropped = [k for k in sd if "layers.1." in k]
    save_file({k: v for k, v in sd.items() if k not in dropped}, str(d / "model.safetensors"),
              metadata={"format": "pt"})
    with pytest.raises(InputError) as e:
        CLIPTextEncoder(d)
    assert "incomplete" in str(e.value) and f"{len(dropped)} missing" in str(e.value)
