"""ModelBundle: everything a sampler needs, saved and loaded as one directory (docs/model_interfaces.md).

Layout of a bundle directory::

    config.json                 {"format": 1, "config": ModelConfig.to_dict(), "hashes": {...},
                                 "content_hash": "..."}
    vae.safetensors / .json     one pair per model (checkpoint.save_model), sha256 recorded in both places
    denoiser.* style_encoder.* hyperlora.*
    normalization.safetensors   mean, std (263,) of the 263-d features; latent_mean, latent_std [7, D]
                                when the VAE standardises its latents (STVAE.set_latent_stats)
    style_prototypes.*          optional (models/prototypes.py): where the adapter's training styles lie in f_θ's
                                embedding, for SamplerConfig.reference_fit_gate; hashed only when present, so a
                                bundle without them keeps its hash

``content_hash()`` is the sha256 of the canonical JSON of (config, per-file hashes): it changes when
any weight, the normalisation or the config changes, and is what run manifests and precompute caches
key on. The text encoder is not saved: it is rebuilt from ``config.text_encoder`` on first use.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch

from hyperlora_core.errors import InputError
from hyperlora_core.fileio import write_text
from hyperlora_core.motion.skeleton import FEATURE_DIM

from .checkpoint import load_model, save_model
from .tensor_file import _write_atomic, file_sha256, read_json, state_bytes, state_sha256
from .config import ModelConfig
from .denoiser import Denoiser
from .hyperlora import HyperLoRA
from .prototypes import PROTOTYPES_FILE, StylePrototypes
from .style_encoder import StyleEncoder
from .vae import STVAE

__all__ = ["ModelBundle"]

_MODELS = ("vae", "denoiser", "style_encoder", "hyperlora")
_STATS = "normalization"


def _canonical_hash(config: dict[str, Any], hashes: dict[str, str]) -> str:
    blob = json.dumps({"config": config, "hashes": hashes}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


# 2: SALAD's timestep embedding (timestep_emb.mlp.*, 256-wide sinusoid) and a recorded noise schedule
# (config.diffusion). Format-1 bundles predate both and cannot be converted: their time MLP is another shape.
BUNDLE_FORMAT = 2


class ModelBundle:
    """Config, VAE, denoiser, style encoder, HyperLoRA, (lazy) text encoder and feature mean/std."""

    def __init__(self, config: ModelConfig, vae: STVAE, denoiser: Denoiser, style_encoder: StyleEncoder,
                 hyperlora: HyperLoRA, mean: torch.Tensor | None = None, std: torch.Tensor | None = None,
                 text_encoder: Any = None, style_prototypes: StylePrototypes | None = None):
        self.config = config
        self.style_prototypes = style_prototypes
        self.vae = vae
        self.denoiser = denoiser
        self.style_encoder = style_encoder
        self.hyperlora = hyperlora
        self.mean = torch.zeros(FEATURE_DIM) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        self.std = torch.ones(FEATURE_DIM) if std is None else torch.as_tensor(std, dtype=torch.float32)
        for name, t in (("mean", self.mean), ("std", self.std)):
            if tuple(t.shape) != (FEATURE_DIM,):
                raise InputError(name, "normalisation vector has the wrong shape", expected=f"({FEATURE_DIM},)",
                                 found=str(tuple(t.shape)))
        self._text_encoder = text_encoder

    @classmethod
    def create(cls, config: ModelConfig, seed: int = 0, mean: torch.Tensor | None = None,
               std: torch.Tensor | None = None) -> "ModelBundle":
        """Freshly initialised models (deterministic in ``seed``), e.g. before training."""
        gen_state = torch.random.get_rng_state()
        try:
            torch.manual_seed(seed)
            vae = STVAE(config.vae)
            den = Denoiser(config.denoiser)
            style = StyleEncoder(config.style_encoder)
            hyper = HyperLoRA(config.hyperlora, den.num_films, den.width)
        finally:
            torch.random.set_rng_state(gen_state)
        return cls(config, vae, den, style, hyper, mean, std)

    # ---- text encoder (built on first use; models/text.py is its own module) ----------------------

    @property
    def text_encoder(self):
        if self._text_encoder is None:
            from hyperlora_core.models.text import load_text_encoder  # heavy (transformers): import lazily

            self._text_encoder = load_text_encoder(self.config.text_encoder)
        return self._text_encoder

    @text_encoder.setter
    def text_encoder(self, encoder) -> None:
        self._text_encoder = encoder

    # ---- normalisation -----------------------------------------------------------------------------

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        return (features - self.mean.to(features)) / self.std.to(features)

    def denormalize(self, features: torch.Tensor) -> torch.Tensor:
        return features * self.std.to(features) + self.mean.to(features)

    # ---- modules -----------------------------------------------------------------------------------

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"vae": self.vae, "denoiser": self.denoiser, "style_encoder": self.style_encoder,
                "hyperlora": self.hyperlora}

    def to(self, device: str | torch.device) -> "ModelBundle":
        for m in self.modules().values():
            m.to(device)
        return self

    def eval(self) -> "ModelBundle":
        for m in self.modules().values():
            m.eval()
        return self

    # ---- save / load / hash ------------------------------------------------------------------------

    def save(self, directory: str | os.PathLike) -> str:
        """Write the bundle directory; returns :meth:`content_hash`."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        sub = {"vae": self.config.vae, "denoiser": self.config.denoiser,
               "style_encoder": self.config.style_encoder, "hyperlora": self.config.hyperlora}
        hashes = {name: save_model(self.modules()[name], sub[name], d, name) for name in _MODELS}
        stats = self._stats_bytes()
        _write_atomic(d / f"{_STATS}.safetensors", stats)
        hashes[_STATS] = hashlib.sha256(stats).hexdigest()
        if self.style_prototypes is not None:
            hashes[PROTOTYPES_FILE] = self.style_prototypes.save(d)
        cfg = self.config.to_dict()
        doc = {"format": BUNDLE_FORMAT, "config": cfg, "hashes": hashes, "content_hash": _canonical_hash(cfg, hashes)}
        write_text(d / "config.json", json.dumps(doc, indent=2, sort_keys=True) + "\n")
        return doc["content_hash"]

    @classmethod
    def load(cls, directory: str | os.PathLike, text_encoder: Any = None) -> "ModelBundle":
        """Read a directory written by :meth:`save` (every file checked against its recorded hash)."""
        from safetensors.torch import load_file

        d = Path(directory)
        cfg_path = d / "config.json"
        if not cfg_path.is_file():
            raise InputError(str(cfg_path), "not a model bundle", expected="a directory written by ModelBundle.save",
                             found="no config.json")
        doc = read_json(cfg_path, "unreadable bundle config")
        if not isinstance(doc, dict) or not isinstance(doc.get("hashes"), dict):
            raise InputError(str(cfg_path), "unreadable bundle config", field="hashes",
                             expected="an object with config and hashes", found=type(doc).__name__)
        fmt = doc.get("format")
        if fmt != BUNDLE_FORMAT:
            hint = (" (format 1: the denoiser's timestep embedding was not SALAD's, and the schedule was not "
                    "recorded; retrain it with jobs/train.py)") if fmt == 1 else ""
            raise InputError(str(cfg_path), "unsupported bundle format" + hint, field="format",
                             expected=str(BUNDLE_FORMAT), found=repr(fmt))
        config = ModelConfig.from_dict(doc.get("config", {}))
        models = {name: load_model(d, name, expect_kind=name) for name in _MODELS}
        for name in _MODELS:
            if doc["hashes"].get(name) != file_sha256(d / f"{name}.safetensors"):
                raise InputError(str(d / f"{name}.safetensors"), "weights differ from the bundle's record",
                                 field=f"hashes.{name}", expected=str(doc["hashes"].get(name)),
                                 found=file_sha256(d / f"{name}.safetensors"))
        stats_path = d / f"{_STATS}.safetensors"
        if not stats_path.is_file() or doc["hashes"].get(_STATS) != file_sha256(stats_path):
            raise InputError(str(stats_path), "normalisation file missing or changed", field=f"hashes.{_STATS}",
                             expected=str(doc["hashes"].get(_STATS)), found="a different or missing file")
        stats = load_file(str(stats_path))
        if ("latent_mean" in stats) != ("latent_std" in stats):
            raise InputError(str(stats_path), "latent statistics are incomplete",
                             expected="both latent_mean and latent_std, or neither", found=", ".join(sorted(stats)))
        if "latent_mean" in stats:
            try:
                models["vae"].set_latent_stats(stats["latent_mean"], stats["latent_std"])
            except ValueError as exc:
                raise InputError(str(stats_path), "unusable latent statistics", found=str(exc)) from exc
        prototypes = None
        if PROTOTYPES_FILE in doc["hashes"]:
            proto_path = d / f"{PROTOTYPES_FILE}.safetensors"
            if not proto_path.is_file() or doc["hashes"][PROTOTYPES_FILE] != file_sha256(proto_path):
                raise InputError(str(proto_path), "style prototypes missing or changed",
                                 field=f"hashes.{PROTOTYPES_FILE}", expected=str(doc["hashes"][PROTOTYPES_FILE]),
                                 found="a different or missing file")
            prototypes = StylePrototypes.load(d)
        bundle = cls(config, models["vae"], models["denoiser"], models["style_encoder"], models["hyperlora"],
                     stats.get("mean"), stats.get("std"), text_encoder, style_prototypes=prototypes)
        bundle._check_matches_config()
        return bundle

    def _check_matches_config(self) -> None:
        pairs = {"vae": (self.vae.cfg, self.config.vae), "denoiser": (self.denoiser.cfg, self.config.denoiser),
                 "style_encoder": (self.style_encoder.cfg, self.config.style_encoder),
                 "hyperlora": (self.hyperlora.cfg, self.config.hyperlora)}
        for name, (have, want) in pairs.items():
            if have != want:
                raise InputError(f"{name}.json", "model config differs from the bundle config", field=name,
                                 expected=str(want.to_dict()), found=str(have.to_dict()))

    def _stats_bytes(self) -> bytes:
        stats = {"mean": self.mean, "std": self.std}
        if self.vae.standardises_latents:  # absent otherwise, so bundles without them keep their bytes and hash
            stats.update(latent_mean=self.vae.latent_mean.detach().cpu(), latent_std=self.vae.latent_std.detach().cpu())
        return state_bytes(stats)

    def hashes(self) -> dict[str, str]:
        """sha256 of each model's (and the normalisation's) safetensors bytes, from the current weights."""
        out = {name: state_sha256(m) for name, m in self.modules().items()}
        out[_STATS] = hashlib.sha256(self._stats_bytes()).hexdigest()
        if self.style_prototypes is not None:
            out[PROTOTYPES_FILE] = state_sha256(self.style_prototypes.tensors())
        return out

    def content_hash(self) -> str:
        """sha256 over the config and every weight file's hash, from the weights as they are now (equal
        to the ``content_hash`` recorded by :meth:`save` for the same weights)."""
        return _canonical_hash(self.config.to_dict(), self.hashes())
