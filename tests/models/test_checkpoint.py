"""Checkpoint I/O: real SALAD / HyperLoRA key names load strictly; bad files fail with file, key and shapes;
our safetensors weights round-trip bit-exactly under a stable content hash.

The reference key lists below are written out from the published code (SALAD ``models/vae``,
``models/denoiser``, ``models/skeleton``; style-salad ``model/lora.py``, ``model/style.py``), not derived
from our modules, so a renamed module fails here.
"""
from __future__ import annotations

import pickle

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.checkpoint import (
    load_hyperlora_adapter,
    load_model,
    load_salad_checkpoint,
    save_model,
)
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.models.layers import sinusoid

SALAD = ModelConfig.salad()
CONTACT = (7, 10, 8, 11)
LAYERS = ["input_blocks.0", "input_blocks.1", "middle_block", "output_blocks.0", "output_blocks.1"]


def salad_vae_shapes(d: int = 32) -> dict[str, tuple[int, ...]]:
    s: dict[str, tuple[int, ...]] = {}
    dims = [7 if j == 0 else 13 if j in CONTACT else 12 for j in range(22)]
    for j, n in enumerate(dims):
        s.update({f"motion_enc.layers.{j}.0.weight": (d, n), f"motion_enc.layers.{j}.0.bias": (d,),
                  f"motion_enc.layers.{j}.2.weight": (d, d), f"motion_enc.layers.{j}.2.bias": (d,),
                  f"motion_dec.layers.{j}.0.weight": (d, d), f"motion_dec.layers.{j}.0.bias": (d,),
                  f"motion_dec.layers.{j}.2.weight": (n, d), f"motion_dec.layers.{j}.2.bias": (n,)})

    def res_conv(prefix: str, joints: int) -> None:
        for c in (2, 5):  # ResSTConv.layers = [norm, act, STConv, norm, act, STConv, dropout]
            p = f"{prefix}.layers.{c}"
            s.update({f"{p}.graph_conv.linear1.weight": (d, d), f"{p}.graph_conv.linear1.bias": (d,),
                      f"{p}.graph_conv.linear2.weight": (d, d), f"{p}.graph_conv.linear2.bias": (d,),
                      f"{p}.adj_matrix": (joints, joints), f"{p}.temp_conv.weight": (d, d, 3),
                      f"{p}.temp_conv.bias": (d,)})

    for level, (j_in, j_out) in enumerate([(22, 12), (12, 7)]):  # n_extra_layers = 1: two convs, then pool
        res_conv(f"conv_enc.layers.{level}.0", j_in)
        res_conv(f"conv_enc.layers.{level}.1", j_in)
        s[f"conv_enc.layers.{level}.2.skeleton_pool"] = (j_out, j_in)
    for level, (j_coarse, j_fine) in enumerate([(7, 12), (12, 22)]):  # unpool, then two convs
        s[f"conv_dec.layers.{level}.0.skeleton_unpool"] = (j_fine, j_coarse)
        res_conv(f"conv_dec.layers.{level}.1", j_fine)
        res_conv(f"conv_dec.layers.{level}.2", j_fine)
    s.update({"dist.weight": (7, d, 2 * d), "dist.bias": (7, 2 * d)})
    return s


def salad_denoiser_shapes(w: int = 256, d: int = 32, ff: int = 1024, e: int = 512) -> dict[str, tuple[int, ...]]:
    s: dict[str, tuple[int, ...]] = {
        "input_process.layers.0.weight": (w, d), "input_process.layers.0.bias": (w,),
        "input_process.layers.2.weight": (w, w), "input_process.layers.2.bias": (w,),
        "output_process.layers.0.weight": (w,), "output_process.layers.0.bias": (w,),
        "output_process.layers.1.weight": (w, w), "output_process.layers.1.bias": (w,),
        "output_process.layers.3.weight": (d, w), "output_process.layers.3.bias": (d,),
        # SALAD's TimestepEmbedding: a 256-wide sinusoid into mlp = Linear(256, W), SiLU, Linear(W, W)
        "timestep_emb.mlp.0.weight": (w, 256), "timestep_emb.mlp.0.bias": (w,),
        "timestep_emb.mlp.2.weight": (w, w), "timestep_emb.mlp.2.bias": (w,),
        "word_emb.weight": (w, e), "word_emb.bias": (w,),
    }
    for layer in LAYERS:
        p = f"transformer.{layer}"
        for attn in ("skel_attn", "temp_attn", "cross_attn"):
            for proj in ("Wq", "Wk", "Wv", "Wo"):
                s[f"{p}.{attn}.{proj}.weight"], s[f"{p}.{attn}.{proj}.bias"] = (w, w), (w,)
        for norm in ("skel_norm", "temp_norm", "cross_src_norm", "cross_tgt_norm", "ffn_norm"):
            s[f"{p}.{norm}.weight"], s[f"{p}.{norm}.bias"] = (w,), (w,)
        s.update({f"{p}.ffn_linear1.weight": (ff, w), f"{p}.ffn_linear1.bias": (ff,),
                  f"{p}.ffn_linear2.weight": (w, ff), f"{p}.ffn_linear2.bias": (w,)})
        for film in ("skel_film", "temp_film", "cross_film", "ffn_film"):
            s[f"{p}.{film}.linear.1.weight"], s[f"{p}.{film}.linear.1.bias"] = (2 * w, w), (2 * w,)
    for i in (0, 1):
        s[f"transformer.skip_blocks.{i}.weight"], s[f"transformer.skip_blocks.{i}.bias"] = (w, 2 * w), (w,)
    return s


def adapter_shapes(w: int = 256, s_dim: int = 256, hidden: int = 512, r: int = 2) -> dict[str, tuple[int, ...]]:
    s: dict[str, tuple[int, ...]] = {}
    for i in (0, 2, 4, 6):  # StyleMLP: Linear(32, 256), ReLU, Linear, ReLU, Linear, ReLU, Linear
        s[f"style_encoder.mlp.{i}.weight"] = (s_dim, 32 if i == 0 else s_dim)
        s[f"style_encoder.mlp.{i}.bias"] = (s_dim,)
    for layer in LAYERS:
        for film in ("skel_film", "temp_film", "cross_film", "ffn_film"):
            p = f"denoiser.transformer.{layer}.{film}.lora"
            s.update({f"{p}.project.0.weight": (hidden, s_dim), f"{p}.project.0.bias": (hidden,),
                      f"{p}.project.2.weight": (s_dim, hidden), f"{p}.project.2.bias": (s_dim,)})
            for head, out in (("head_A", r * w), ("head_B", 2 * w * r)):  # LayerNorm, Linear, GELU, Linear
                s.update({f"{p}.{head}.0.weight": (s_dim,), f"{p}.{head}.0.bias": (s_dim,),
                          f"{p}.{head}.1.weight": (s_dim, s_dim), f"{p}.{head}.1.bias": (s_dim,),
                          f"{p}.{head}.3.weight": (out, s_dim), f"{p}.{head}.3.bias": (out,)})
    return s


def random_state(shapes: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(v, generator=g) for k, v in shapes.items()}


def test_a_salad_vae_checkpoint_loads_strictly(tmp_path):
    sd = random_state(salad_vae_shapes())
    path = tmp_path / "net_best_fid.tar"
    torch.save({"vae": sd, "epoch": 100, "total_it": 5}, path)
    vae = load_salad_checkpoint(path, "vae")
    ours = vae.state_dict()
    assert set(ours) == set(sd)
    assert all(torch.equal(ours[k], sd[k]) for k in sd)
    assert vae.encode(torch.randn(1, 8, 263))[0].shape == (1, 2, 7, 32)


def test_a_salad_denoiser_checkpoint_loads_strictly_without_its_clip_keys(tmp_path):
    sd = random_state(salad_denoiser_shapes())
    path = tmp_path / "net_best_fid.tar"
    torch.save({"denoiser": {**sd, "clip_model.model.text_model.embeddings.token_embedding.weight": torch.zeros(3, 4)}},
               path)
    den = load_salad_checkpoint(path, "denoiser")
    assert all(torch.equal(den.state_dict()[k], sd[k]) for k in sd)
    assert den.num_films == 20


def test_a_stored_sinusoid_table_is_checked_then_dropped(tmp_path):
    sd = random_state(salad_denoiser_shapes())
    good = tmp_path / "good.tar"
    torch.save({"denoiser": {**sd, "pos_emb.pe": sinusoid(torch.arange(5000), 256)[:, None]}}, good)
    load_salad_checkpoint(good, "denoiser")
    bad = tmp_path / "bad.tar"
    torch.save({"denoiser": {**sd, "pos_emb.pe": torch.randn(5000, 1, 256)}}, bad)
    with pytest.raises(InputError, match="pos_emb.pe"):
        load_salad_checkpoint(bad, "denoiser")


def test_a_hyperlora_adapter_loads_strictly_into_style_encoder_and_hypernetworks(tmp_path):
    sd = random_state(adapter_shapes())
    path = tmp_path / "latest.ckpt"
    torch.save(sd, path)
    style, hyper = load_hyperlora_adapter(path)
    assert torch.equal(style.mlp[6].weight, sd["style_encoder.mlp.6.weight"])
    # generator order: input_blocks.0 temp, skel, cross, ffn, input_blocks.1 temp, ...
    assert torch.equal(hyper.nets[1].head_A[3].weight, sd["denoiser.transformer.input_blocks.0.skel_film.lora.head_A.3.weight"])
    assert torch.equal(hyper.nets[8].project[0].bias, sd["denoiser.transformer.middle_block.temp_film.lora.project.0.bias"])
    assert torch.equal(hyper.nets[19].head_B[0].weight, sd["denoiser.transformer.output_blocks.1.ffn_film.lora.head_B.0.weight"])


def test_wrong_shape_names_file_key_expected_and_found(tmp_path):
    sd = random_state(salad_vae_shapes())
    sd["dist.weight"] = torch.zeros(7, 32, 32)
    path = tmp_path / "vae_bad.tar"
    torch.save({"vae": sd}, path)
    with pytest.raises(InputError) as err:
        load_salad_checkpoint(path, "vae")
    msg = str(err.value)
    assert str(path) in msg and "dist.weight" in msg and "(7, 32, 64)" in msg and "(7, 32, 32)" in msg
    assert err.value.field == "dist.weight"


def test_missing_and_unexpected_keys_are_listed(tmp_path):
    sd = random_state(adapter_shapes())
    del sd["denoiser.transformer.middle_block.cross_film.lora.head_B.3.bias"]
    sd["denoiser.transformer.middle_block.cross_film.lora.gate"] = torch.zeros(1)
    path = tmp_path / "adapter.ckpt"
    torch.save(sd, path)
    with pytest.raises(InputError) as err:
        load_hyperlora_adapter(path)
    msg = str(err.value)
    assert str(path) in msg
    assert "1 missing key(s): denoiser.transformer.middle_block.cross_film.lora.head_B.3.bias (1024)" in msg
    assert "1 unexpected key(s): denoiser.transformer.middle_block.cross_film.lora.gate (1)" in msg


def test_an_adapter_for_another_width_is_rejected(tmp_path):
    path = tmp_path / "adapter.ckpt"
    torch.save(random_state(adapter_shapes(w=128)), path)
    with pytest.raises(InputError, match=r"head_A.3.weight expected \(512, 256\) found \(256, 256\)"):
        load_hyperlora_adapter(path)


def test_truncated_and_corrupt_files_name_the_file(tmp_path):
    path = tmp_path / "net_best_fid.tar"
    torch.save({"vae": random_state(salad_vae_shapes())}, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="net_best_fid.tar.*unreadable checkpoint"):
        load_salad_checkpoint(path, "vae")
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(InputError, match="junk.tar"):
        load_salad_checkpoint(junk, "vae")
    with pytest.raises(InputError, match="not found"):
        load_salad_checkpoint(tmp_path / "absent.tar", "vae")


def test_pickled_code_is_refused(tmp_path):
    path = tmp_path / "evil.tar"
    with open(path, "wb") as f:
        pickle.dump({"vae": {"x": pickle.loads}}, f, protocol=2)  # weights_only must refuse a pickled callable
    with pytest.raises(InputError, match="evil.tar"):
        load_salad_checkpoint(path, "vae")


def test_the_wrong_part_is_reported(tmp_path):
    path = tmp_path / "net_best_fid.tar"
    torch.save({"denoiser": {"a": torch.zeros(1)}, "vae_opt": torch.zeros(1)}, path)
    with pytest.raises(InputError, match="no 'vae' entry"):
        load_salad_checkpoint(path, "vae")


# ---- our own weights -----------------------------------------------------------------------------

TINY = ModelConfig.embedded()


def test_safetensors_round_trip_is_exact_and_hashed(tmp_path):
    from hyperlora_core.models.denoiser import Denoiser

    torch.manual_seed(0)
    den = Denoiser(TINY.denoiser).eval()
    h1 = save_model(den, TINY.denoiser, tmp_path, "denoiser")
    h2 = save_model(den, TINY.denoiser, tmp_path / "again", "denoiser")
    assert h1 == h2  # same weights, same bytes, same hash
    back = load_model(tmp_path, "denoiser", expect_kind="denoiser")
    z, t = torch.randn(2, 4, 7, 16), torch.tensor([3, 900])
    text, mask = torch.randn(2, 5, 384), torch.ones(2, 5, dtype=torch.bool)
    assert torch.equal(back(z, t, text, mask), den(z, t, text, mask))
    with torch.no_grad():
        den.word_emb.bias[0] += 1
    assert save_model(den, TINY.denoiser, tmp_path / "changed", "denoiser") != h1


def test_a_tampered_weight_file_is_refused(tmp_path):
    from hyperlora_core.models.style_encoder import StyleEncoder

    save_model(StyleEncoder(TINY.style_encoder), TINY.style_encoder, tmp_path, "style_encoder")
    f = tmp_path / "style_encoder.safetensors"
    data = bytearray(f.read_bytes())
    data[-1] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(InputError, match="hash"):
        load_model(tmp_path, "style_encoder")


# ---- the shared file pair: save_tensor_file / load_tensor_file ------------------------------------


def test_tensor_file_round_trip_layout_and_hash(tmp_path):
    import json

    from hyperlora_core.models.checkpoint import (
        file_sha256,
        load_tensor_file,
        save_tensor_file,
        state_sha256,
        tensor_file_paths,
    )

    tensors = {"b.weight": torch.randn(3, 4), "a.count": torch.arange(5), "norm.std": torch.ones(7).double()}
    doc = {"config": {"width": 4}, "classes": ["x", "y"]}
    digest = save_tensor_file(tmp_path / "sub", "thing", "widget", tensors, doc)
    meta_path, weights = tensor_file_paths(tmp_path / "sub", "thing")
    assert (meta_path.name, weights.name) == ("thing.json", "thing.safetensors")
    assert digest == file_sha256(weights) == state_sha256(tensors)
    meta = {**doc, "kind": "widget", "sha256": digest, "format": 1}
    assert meta_path.read_text(encoding="utf-8") == json.dumps(meta, indent=2, sort_keys=True) + "\n"
    assert sorted(p.name for p in meta_path.parent.iterdir()) == ["thing.json", "thing.safetensors"]  # no .tmp left
    back, back_doc = load_tensor_file(tmp_path / "sub", "thing", "widget")
    assert back_doc == meta
    assert back.keys() == tensors.keys()
    for k, v in tensors.items():
        assert back[k].dtype == v.dtype and torch.equal(back[k], v)
    with pytest.raises(ValueError, match="sha256"):
        save_tensor_file(tmp_path, "bad", "widget", tensors, {"sha256": "mine"})


def test_tensor_file_rejections_name_file_field_expected_and_found(tmp_path):
    import hashlib
    import json
    import shutil

    from hyperlora_core.models.checkpoint import load_tensor_file, save_tensor_file

    good = tmp_path / "good"
    digest = save_tensor_file(good, "w", "widget", {"x": torch.zeros(2)}, {"config": {}})

    def broken(tag, mutate):
        d = tmp_path / tag
        shutil.copytree(good, d)
        mutate(d / "w.json", d / "w.safetensors")
        with pytest.raises(InputError) as e:
            load_tensor_file(d, "w", "widget", what="gadget", writer="save_gadget", kind_problem="not a widget")
        return e.value

    e = broken("no_json", lambda j, s: j.unlink())
    assert (e.source, e.problem, e.expected, e.found) == (
        str(tmp_path / "no_json" / "w.json"), "gadget file not found", "a file written by save_gadget", "no such file")
    e = broken("no_weights", lambda j, s: s.unlink())
    assert e.source.endswith("w.safetensors") and e.problem == "gadget file not found"
    e = broken("bad_json", lambda j, s: j.write_text("{oops"))
    assert e.source.endswith("w.json") and e.problem == "unreadable gadget JSON" and e.found.startswith("JSONDecodeError")
    e = broken("wrong_kind", lambda j, s: j.write_text(json.dumps({"kind": "vae", "sha256": digest})))
    assert (e.problem, e.field, e.expected, e.found) == ("not a widget", "kind", "'widget'", "'vae'")
    e = broken("not_an_object", lambda j, s: j.write_text("[1, 2]"))
    assert (e.field, e.expected, e.found) == ("kind", "'widget'", "'list'")
    e = broken("tampered", lambda j, s: s.write_bytes(s.read_bytes()[:-1] + b"\x01"))
    assert e.source.endswith("w.safetensors") and e.field == "sha256" and e.expected == digest and e.found != digest
    assert "hash" in e.problem

    def truncate_and_rehash(j, s):
        s.write_bytes(s.read_bytes()[:20])
        j.write_text(json.dumps({"kind": "widget", "sha256": hashlib.sha256(s.read_bytes()).hexdigest()}))

    e = broken("truncated", truncate_and_rehash)
    assert e.source.endswith("w.safetensors") and e.problem == "unreadable safetensors file"
    assert e.expected == "a complete safetensors file" and e.found.startswith("SafetensorError")


def test_adapter_keys_split_into_style_encoder_and_film_generators_by_name():
    """The public splitter on its own (load_hyperlora_adapter checks the key set first): a denoiser key that is not
    a FiLM generator's low-rank head belongs to neither part and is refused by name, not mapped."""
    from hyperlora_core.models.checkpoint import adapter_state_dicts
    from hyperlora_core.models.layers import film_names

    names = film_names(3)
    t = torch.zeros(1)
    style, hyper = adapter_state_dicts({"style_encoder.mlp.0.weight": t,
                                        f"denoiser.{names[5]}.lora.head_A.0.weight": t,
                                        f"denoiser.{names[0]}.lora.head_B.1.bias": t}, 3, "a.ckpt")
    assert list(style) == ["mlp.0.weight"]
    assert sorted(hyper) == ["nets.0.head_B.1.bias", "nets.5.head_A.0.weight"]
    for key in (f"denoiser.{names[5]}.proj.weight", "denoiser.transformer.9.temp_film.lora.head_A.0.weight",
                "hyperlora.nets.0.head_A.0.weight"):
        with pytest.raises(InputError) as err:
            adapter_state_dicts({"style_encoder.mlp.0.weight": t, key: t}, 3, "a.ckpt")
        assert str(err.value).startswith(f"a.ckpt: 1 adapter key(s) belong to no style encoder or FiLM generator: "
                                         f"{key}; field {key}; expected style_encoder.* or ")
