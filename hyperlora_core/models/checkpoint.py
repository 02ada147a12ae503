"""Checkpoint I/O (docs/design.md §4 "Real checkpoints"; docs/model_interfaces.md).

Reference files, read with ``torch.load(path, map_location="cpu", weights_only=True)`` only (no pickled
code ever runs):

* SALAD ``net_best_fid.tar``: a dict with ``'vae'`` or ``'denoiser'`` -> state dict (other entries such
  as optimizer state are ignored). Frozen-CLIP keys (``clip_model.*``) are dropped; a bare state dict is
  accepted too. :func:`load_salad_checkpoint` builds the module and loads it strictly.
* HyperLoRA adapter: a flat state dict of the trained parameters, ``style_encoder.mlp.<i>.*`` and
  ``denoiser.transformer.<layer>.<x>_film.lora.<project|head_A|head_B>.<i>.*``;
  :func:`load_hyperlora_adapter` maps the latter onto ``HyperLoRA.nets.<f>`` (f = position of
  ``transformer.<layer>.<x>_film`` in :func:`~hyperlora_core.models.layers.film_names`).

Every mismatch is an :class:`~hyperlora_core.errors.InputError` naming the file, the missing and
unexpected keys and each shape mismatch (key, expected shape, found shape); truncated or corrupt files
are reported with the file name and the reader's complaint.

Our own weights: ``<name>.safetensors`` + ``<name>.json`` (kind, config, sha256 of the safetensors bytes)
via :func:`save_model` / :func:`load_model`; loading re-hashes the file and refuses a mismatch. The file
pair itself is :mod:`.tensor_file`, shared with the evaluation models (style classifier, text-motion
evaluator); its names stay importable from here.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import torch
import torch.nn as nn

from hyperlora_core.errors import InputError

from .config import DenoiserConfig, HyperLoRAConfig, ModelConfig, StyleEncoderConfig, VAEConfig
from .denoiser import Denoiser
from .hyperlora import HyperLoRA
from .layers import film_names
from .style_encoder import StyleEncoder
from .tensor_file import (_check_tensor_hash, _read_safetensors, _read_tensor_doc, file_sha256, load_tensor_file,
                          save_tensor_file, state_bytes, state_sha256, tensor_file_paths)
from .vae import STVAE

__all__ = [
    "read_torch_checkpoint", "salad_state_dict", "load_salad_checkpoint", "adapter_state_dicts",
    "load_hyperlora_adapter", "reference_adapter_state_dict", "check_state", "load_state_dict_strict",
    "save_model", "state_bytes", "state_sha256",
    "load_model", "file_sha256", "MODEL_KINDS", "save_tensor_file", "load_tensor_file", "tensor_file_paths",
]

_PARTS = ("vae", "denoiser")
_DROP_PREFIXES = ("clip_model.",)  # the frozen CLIP text tower, never part of our denoiser
_SHOW = 8  # keys listed per category in an error message


def read_torch_checkpoint(path: str | os.PathLike) -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` with file-named errors."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "checkpoint file not found", expected="an existing file",
                         found="no such file" if not p.exists() else "not a regular file")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated zip, bad pickle, a pickled class weights_only refuses, ...
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise InputError(str(p), "unreadable checkpoint (truncated, corrupt or not a weights-only torch file)",
                         expected="a complete torch.save file loadable with weights_only=True",
                         found=f"{type(e).__name__}: {msg[:300]}") from None


def _as_state_dict(obj: Any, source: str, field: str | None) -> dict[str, torch.Tensor]:
    if not isinstance(obj, Mapping):
        raise InputError(source, "not a state dict", field=field, expected="a mapping of name -> tensor",
                         found=type(obj).__name__)
    bad = [k for k, v in obj.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor)]
    if bad:
        k = bad[0]
        raise InputError(source, "state dict holds a non-tensor entry", field=str(k), expected="a tensor",
                         found=type(obj[k]).__name__)
    return dict(obj)


def salad_state_dict(path: str | os.PathLike, part: str) -> dict[str, torch.Tensor]:
    """The ``part`` ('vae' | 'denoiser') state dict of a SALAD checkpoint, CLIP keys removed."""
    if part not in _PARTS:
        raise InputError("part", "unknown checkpoint part", expected=f"one of {_PARTS}", found=repr(part))
    obj = read_torch_checkpoint(path)
    src = str(path)
    if isinstance(obj, Mapping) and part in obj:
        sd = _as_state_dict(obj[part], src, part)
    elif isinstance(obj, Mapping) and obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        sd = _as_state_dict(obj, src, None)  # a bare state dict
    else:
        found = sorted(map(str, obj))[:10] if isinstance(obj, Mapping) else type(obj).__name__
        raise InputError(src, f"no '{part}' entry in the checkpoint", field=part,
                         expected=f"a dict with key '{part}' (SALAD net_best_fid.tar) or a bare state dict",
                         found=f"keys {found}" if isinstance(obj, Mapping) else found)
    sd = {k: v for k, v in sd.items() if not k.startswith(_DROP_PREFIXES)}
    return _take_sinusoid_tables(sd, src) if part == "denoiser" else sd


# Non-learned sinusoid tables a reference denoiser may store as buffers; ours recompute them, so a
# stored table is checked against ours (a different layout would silently change every output) and dropped.
_SINUSOID_KEYS = ("pos_emb.pe", "timestep_emb.pe")


def _take_sinusoid_tables(sd: dict[str, torch.Tensor], source: str) -> dict[str, torch.Tensor]:
    from .layers import sinusoid

    for key in _SINUSOID_KEYS:
        if key not in sd:
            continue
        table = sd.pop(key).to(torch.float32)
        width = table.shape[-1]
        rows = table.reshape(-1, width)
        n = min(rows.shape[0], 1000)
        ours = sinusoid(torch.arange(n), width)
        if not torch.allclose(rows[:n], ours, atol=1e-4):
            raise InputError(source, "stored sinusoid table differs from the one this model computes", field=key,
                             expected="sin on even, cos on odd channels, frequencies 10000^(-2i/W)",
                             found=f"a table of shape {_fmt_shape(table)} with other values")
    return sd


def _fmt_shape(t: torch.Tensor | torch.Size) -> str:
    return "(" + ", ".join(str(int(s)) for s in (t.shape if isinstance(t, torch.Tensor) else t)) + ")"


def check_state(expected: Mapping[str, torch.Tensor], state: Mapping[str, torch.Tensor], source: str,
                what: str) -> None:
    """Require ``state`` to have exactly the keys and shapes of ``expected``; one InputError lists every
    missing key, unexpected key and shape mismatch (key, expected shape, found shape)."""
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    shapes = [(k, expected[k].shape, state[k].shape) for k in expected
              if k in state and expected[k].shape != state[k].shape]
    if not (missing or unexpected or shapes):
        return

    def listing(items: list[str]) -> str:
        return ", ".join(items[:_SHOW]) + (f", ... ({len(items) - _SHOW} more)" if len(items) > _SHOW else "")

    parts = []
    if missing:
        parts.append(f"{len(missing)} missing key(s): " + listing([f"{k} {_fmt_shape(expected[k])}" for k in missing]))
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected key(s): "
                     + listing([f"{k} {_fmt_shape(state[k])}" for k in unexpected]))
    if shapes:
        parts.append(f"{len(shapes)} shape mismatch(es): "
                     + listing([f"{k} expected {_fmt_shape(e)} found {_fmt_shape(f)}" for k, e, f in shapes]))
    if shapes:
        k, e, f = shapes[0]
        field, exp, found = k, f"shape {_fmt_shape(e)}", f"shape {_fmt_shape(f)}"
    elif missing:
        field, exp, found = missing[0], f"a tensor of shape {_fmt_shape(expected[missing[0]])}", "no such key"
    else:
        field, exp, found = unexpected[0], f"no such key in the {what}", f"a tensor of shape {_fmt_shape(state[unexpected[0]])}"
    raise InputError(source, f"checkpoint does not match the {what}: " + "; ".join(parts),
                     field=field, expected=exp, found=found)


def load_state_dict_strict(module: nn.Module, state: Mapping[str, torch.Tensor], source: str,
                           what: str | None = None) -> nn.Module:
    """Copy ``state`` into ``module`` after :func:`check_state` (exact keys and shapes)."""
    own = module.state_dict()
    check_state(own, state, source, what or type(module).__name__)
    with torch.no_grad():
        module.load_state_dict({k: v.to(own[k].dtype) for k, v in state.items()}, strict=True)
    return module


def load_salad_checkpoint(path: str | os.PathLike, part: str = "vae",
                          cfg: VAEConfig | DenoiserConfig | None = None) -> STVAE | Denoiser:
    """Build the SALAD ``part`` (sizes from ``cfg``, default :meth:`ModelConfig.salad`) and load it strictly."""
    sd = salad_state_dict(path, part)
    if part == "vae":
        module: nn.Module = STVAE(cfg if cfg is not None else ModelConfig.salad().vae)
    else:
        module = Denoiser(cfg if cfg is not None else ModelConfig.salad().denoiser)
    return load_state_dict_strict(module, sd, str(path)).eval()


# ---- HyperLoRA adapter -----------------------------------------------------------------------------

_SE = "style_encoder."
_DEN = "denoiser."
_LORA = ".lora."


def adapter_state_dicts(state: Mapping[str, torch.Tensor], n_layers: int, source: str
                        ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Split a reference adapter state dict into (style encoder state, HyperLoRA state), renaming
    ``denoiser.<film path>.lora.<rest>`` to ``nets.<f>.<rest>``."""
    index = {name: f for f, name in enumerate(film_names(n_layers))}
    style, hyper, unknown = {}, {}, []
    for k, v in state.items():
        if k.startswith(_SE):
            style[k[len(_SE):]] = v
        elif k.startswith(_DEN) and _LORA in k:
            film_path, rest = k[len(_DEN):].split(_LORA, 1)
            if film_path in index:
                hyper[f"nets.{index[film_path]}.{rest}"] = v
            else:
                unknown.append(k)
        else:
            unknown.append(k)
    if unknown:
        raise InputError(source, f"{len(unknown)} adapter key(s) belong to no style encoder or FiLM generator: "
                         + ", ".join(unknown[:_SHOW]), field=unknown[0],
                         expected="style_encoder.* or denoiser.transformer.<layer>.<temp|skel|cross|ffn>_film.lora.*",
                         found=unknown[0])
    return style, hyper


def reference_adapter_state_dict(style_encoder: StyleEncoder, hyperlora: HyperLoRA, n_layers: int
                                 ) -> dict[str, torch.Tensor]:
    """Our modules' weights under the reference adapter key names (the inverse of the loader)."""
    names = film_names(n_layers)
    out = {_SE + k: v for k, v in style_encoder.state_dict().items()}
    for k, v in hyperlora.state_dict().items():
        _, f, rest = k.split(".", 2)
        out[f"{_DEN}{names[int(f)]}{_LORA}{rest}"] = v
    return out


def load_hyperlora_adapter(path: str | os.PathLike, cfg: ModelConfig | None = None
                           ) -> tuple[StyleEncoder, HyperLoRA]:
    """Build f_θ and f_ψ (sizes from ``cfg``, default :meth:`ModelConfig.salad`) and load a reference
    HyperLoRA adapter state dict strictly; mismatches are reported in the file's own key names."""
    cfg = cfg if cfg is not None else ModelConfig.salad()
    src = str(path)
    state = _as_state_dict(read_torch_checkpoint(path), src, None)
    style = StyleEncoder(cfg.style_encoder)
    hyper = HyperLoRA(cfg.hyperlora, cfg.denoiser.num_films, cfg.denoiser.width)
    check_state(reference_adapter_state_dict(style, hyper, cfg.denoiser.n_layers), state, src, "HyperLoRA adapter")
    style_sd, hyper_sd = adapter_state_dicts(state, cfg.denoiser.n_layers, src)
    load_state_dict_strict(style, style_sd, src)
    load_state_dict_strict(hyper, hyper_sd, src)
    return style.eval(), hyper.eval()


# ---- our own weights: safetensors + JSON ----------------------------------------------------------

MODEL_KINDS: dict[str, tuple[type, type]] = {
    "vae": (STVAE, VAEConfig),
    "denoiser": (Denoiser, DenoiserConfig),
    "style_encoder": (StyleEncoder, StyleEncoderConfig),
    "hyperlora": (HyperLoRA, HyperLoRAConfig),
}


def _kind_of(module: nn.Module) -> str:
    for kind, (cls, _) in MODEL_KINDS.items():
        if isinstance(module, cls):
            return kind
    raise TypeError(f"save_model: unsupported module type {type(module).__name__}")


def save_model(module: nn.Module, cfg: Any, directory: str | os.PathLike, name: str) -> str:
    """Write ``<name>.safetensors`` and ``<name>.json`` (kind, config, sha256); return the sha256."""
    kind = _kind_of(module)
    if getattr(module, "cfg", cfg) != cfg:
        raise ValueError(f"save_model({name!r}): cfg differs from the config the module was built with")
    doc: dict[str, Any] = {"config": cfg.to_dict()}
    if kind == "hyperlora":
        doc["num_films"], doc["film_in"], doc["film_out"] = module.num_films, module.film_in, module.film_out
    return save_tensor_file(directory, name, kind, module.state_dict(), doc)


def load_model(directory: str | os.PathLike, name: str, expect_kind: str | None = None) -> nn.Module:
    """Rebuild a module saved by :func:`save_model` (config from the JSON, weights checked by hash).

    The file steps are :func:`load_tensor_file`'s; the kind check is its own (any of
    :data:`MODEL_KINDS`, or exactly ``expect_kind``), and the weights are read only once the config and
    sizes have been checked."""
    meta_path, weights = tensor_file_paths(directory, name)
    meta = _read_tensor_doc(directory, name, "model", "save_model")
    kind = meta.get("kind") if isinstance(meta, dict) else None
    if kind not in MODEL_KINDS or (expect_kind is not None and kind != expect_kind):
        raise InputError(str(meta_path), "wrong model kind", field="kind",
                         expected=expect_kind or f"one of {sorted(MODEL_KINDS)}", found=repr(kind))
    _check_tensor_hash(weights, meta)
    cls, cfg_cls = MODEL_KINDS[kind]
    if not isinstance(meta.get("config"), dict):  # no silent defaults: the sizes would be guessed
        raise InputError(str(meta_path), "model config missing", field="config", expected="a JSON object of sizes",
                         found=type(meta.get("config")).__name__ if "config" in meta else "no config key")
    cfg = cfg_cls.from_dict(meta["config"])
    if kind == "hyperlora":
        dims = [meta.get(k) for k in ("num_films", "film_in", "film_out")]
        if not all(isinstance(v, int) and v > 0 for v in dims):
            raise InputError(str(meta_path), "HyperLoRA sizes missing", field="num_films/film_in/film_out",
                             expected="three positive ints", found=str(dims))
        module: nn.Module = cls(cfg, *dims)
    else:
        module = cls(cfg)
    return load_state_dict_strict(module, _read_safetensors(weights), str(weights)).eval()
