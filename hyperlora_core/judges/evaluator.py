"""Our text–motion matching evaluator: the judge of content preservation (docs/design.md §6: R-Precision,
MM Dist, FID, Diversity), trained contrastively on whatever HumanML3D-layout corpus is at hand.

It plays the role of the T2M evaluator of Guo et al. 2022 ("Generating Diverse and Natural 3D Human
Motions from Text", §5 / supplementary: a motion encoder and a text encoder mapped into one space where
matching pairs are close), whose published weights :mod:`.t2m` loads. Numbers from this model are on its
own scale: comparable between runs of the same weights, never with the paper's table; use :mod:`.t2m`
for those.

Design (and why):

* **Motion side** -- a per-frame MLP ``263 -> W``, two strided ``Conv1d(k=4, s=2, p=1)`` layers that cut
  time by 4 (the same unit T2M's ``MovementConvEncoder`` uses, which is why clips are cut to a multiple of
  4 frames; it also makes the GRU four times shorter), a bidirectional GRU over the real units (packed,
  so padding is never read), its two final states -> MLP -> ``D``. Padded frames are zeroed before each
  conv, which makes a padded clip give exactly the embedding of the same clip alone.
* **Text side** -- the project's frozen text encoder (token features ``[B, L, E]`` and mask) -> a linear
  map to ``W`` -> masked mean and an attention pool (one learned score per token) -> MLP -> ``D``. The
  frozen encoder keeps training small and fast; the pools let the head weigh the content words.
* **Space** -- both embeddings are L2-normalised. Training is InfoNCE whose logits are the *negative
  squared Euclidean distance* ``-|t - m|^2 / (2 tau)`` (on the unit sphere this is ``cos / tau`` up to a
  per-row constant), so the training objective ranks exactly as the Euclidean R-Precision does, and every
  metric is computed the T2M way, with Euclidean distances. T2M instead uses unnormalised 512-d
  embeddings and a margin loss with one shifted negative per batch (``text-to-motion``
  ``networks/trainers.py``); InfoNCE with all in-batch negatives learns far faster, which matters for a
  model trained in seconds on a small corpus. No extra scale is applied: it would multiply MM Dist and
  sqrt(FID) by a constant and make nothing comparable that is not already.

Motion preprocessing (:func:`clip_length`): a clip of T frames keeps its first
``min(T, max_frames) // 4 * 4`` frames (``max_frames`` 196, unit 4), as HumanML3D
evaluation cuts to a multiple of the unit (``text-to-motion`` ``data/dataset.py``,
``Text2MotionDatasetV2``). The reference also crops at a random offset and, one time in three, drops one
more unit; here the scorer starts at frame 0 and never drops, so an embedding is a function of the clip
(training still crops at a random offset).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.utils.rnn import pack_padded_sequence

from hyperlora_core.errors import InputError
from hyperlora_core.typed_config import TypedConfig, positive_ints
from hyperlora_core.motion.skeleton import FEATURE_DIM, FRAME_UNIT, MAX_FRAMES

# Frames per step of the motion GRU: the two stride-2 convs halve time twice. Lengths are multiples of it,
# as in HumanML3D evaluation (T2M's unit_length 4, the same reason: its MovementConvEncoder).
UNIT = FRAME_UNIT

__all__ = ["UNIT", "EvaluatorConfig", "TextMotionEvaluator", "clip_length", "pad_motions", "MotionTextScorer",
           "SCORER_KIND"]


@dataclass(frozen=True)
class EvaluatorConfig(TypedConfig):
    """Sizes of :class:`TextMotionEvaluator` and its training; the only place their defaults live.

    The defaults are the embedded (laptop) size, ``width`` 128 and ``embed_dim`` 256: enough for the
    procedural corpus and trained in about a minute on a CPU. :meth:`full` is the size for real
    HumanML3D (width 512, embedding 512, T2M's co-embedding width). ``text_dim`` must equal the text
    encoder's token width (384 for the default MiniLM, 512 for CLIP ViT-B/32).
    """

    feature_dim: int = FEATURE_DIM
    text_dim: int = 384
    width: int = 128
    embed_dim: int = 256
    dropout: float = 0.1
    max_frames: int = MAX_FRAMES
    # training (recorded with the weights so a saved evaluator says how it was made)
    temperature: float = 0.1
    batch_size: int = 32

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> InputError:
            return InputError("EvaluatorConfig", "invalid evaluator config value", field=name, expected=expected,
                              found=repr(getattr(self, name)))

        positive_ints(self, "feature_dim", "text_dim", "width", "embed_dim", "max_frames", "batch_size")
        if self.batch_size < 2:
            raise bad("batch_size", "an int >= 2 (contrastive training needs negatives)")
        if self.max_frames < UNIT:
            raise bad("max_frames", f"an int >= {UNIT} (one unit)")
        if not isinstance(self.dropout, (int, float)) or isinstance(self.dropout, bool) or not 0 <= self.dropout < 1:
            raise bad("dropout", "a float in [0, 1)")
        if not isinstance(self.temperature, (int, float)) or isinstance(self.temperature, bool) \
                or not self.temperature > 0:
            raise bad("temperature", "a float > 0")

    @classmethod
    def full(cls, text_dim: int = 384) -> "EvaluatorConfig":
        """The size for real HumanML3D: width and embedding 512 (T2M's ``dim_coemb_hidden``)."""
        return cls(text_dim=text_dim, width=512, embed_dim=512)



def clip_length(frames: int, max_frames: int = MAX_FRAMES, unit: int = UNIT) -> int:
    """How many leading frames of a ``frames``-long clip the evaluator reads (see the module docstring)."""
    return min(int(frames), max_frames) // unit * unit


def pad_motions(motions: Sequence[np.ndarray], cfg: EvaluatorConfig, source: str = "motions"
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Cut each ``(T, feature_dim)`` clip with :func:`clip_length` and zero-pad: ``([B, T', F], lengths [B])``.

    ``T'`` is the longest cut length. Clips shorter than one unit, of the wrong width or with
    non-finite values raise :class:`InputError` naming the clip's index.
    """
    if len(motions) == 0:
        raise InputError(source, "no motions given", expected="at least one (T, 263) array", found="0")
    cut = []
    for i, m in enumerate(motions):
        a = np.asarray(m)
        if a.ndim != 2 or a.shape[1] != cfg.feature_dim:
            raise InputError(source, "motion has the wrong shape", field=f"[{i}]",
                             expected=f"(T, {cfg.feature_dim})", found=str(tuple(a.shape)))
        n = clip_length(a.shape[0], cfg.max_frames)
        if n < UNIT:
            raise InputError(source, "motion too short for the evaluator", field=f"[{i}]",
                             expected=f">= {UNIT} frames", found=f"{a.shape[0]} frames")
        a = a[:n].astype(np.float32, copy=False)
        if not np.isfinite(a).all():
            raise InputError(source, "motion has non-finite values", field=f"[{i}]",
                             found=f"{int((~np.isfinite(a)).sum())} values")
        cut.append(a)
    lengths = torch.tensor([len(a) for a in cut], dtype=torch.long)
    out = torch.zeros(len(cut), int(lengths.max()), cfg.feature_dim, dtype=torch.float32)
    for i, a in enumerate(cut):
        out[i, : len(a)] = torch.from_numpy(np.ascontiguousarray(a))
    return out, lengths


class TextMotionEvaluator(nn.Module):
    """Motion and text encoders into one L2-normalised ``embed_dim`` space (module docstring for the design)."""

    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.cfg = cfg
        w, d, p = cfg.width, cfg.embed_dim, cfg.dropout
        self.frame_net = nn.Sequential(nn.Linear(cfg.feature_dim, w), nn.LayerNorm(w), nn.LeakyReLU(0.2),
                                       nn.Dropout(p), nn.Linear(w, w))
        # two stride-2 convs: time / 4, one output per T2M "unit"; k=4, p=1 as T2M's MovementConvEncoder
        self.down = nn.ModuleList([nn.Conv1d(w, w, 4, 2, 1), nn.Conv1d(w, w, 4, 2, 1)])
        self.gru = nn.GRU(w, w, batch_first=True, bidirectional=True)
        self.motion_out = nn.Sequential(nn.Linear(2 * w, w), nn.LayerNorm(w), nn.LeakyReLU(0.2), nn.Dropout(p),
                                        nn.Linear(w, d))
        self.text_in = nn.Sequential(nn.Linear(cfg.text_dim, w), nn.LeakyReLU(0.2))
        self.text_score = nn.Linear(w, 1)
        self.text_out = nn.Sequential(nn.Linear(2 * w, w), nn.LayerNorm(w), nn.LeakyReLU(0.2), nn.Dropout(p),
                                      nn.Linear(w, d))

    def embed_motion(self, features: torch.Tensor, lengths: torch.Tensor | Sequence[int]) -> torch.Tensor:
        """``features`` normalised ``[B, T, feature_dim]``, ``lengths`` ``[B]`` (multiples of :data:`UNIT`,
        at most T) -> ``[B, embed_dim]`` unit vectors. Frames at or past a clip's length are never read."""
        cfg = self.cfg
        if features.dim() != 3 or features.shape[-1] != cfg.feature_dim:
            raise InputError("embed_motion", "features have the wrong shape", field="features",
                             expected=f"[B, T, {cfg.feature_dim}]", found=str(tuple(features.shape)))
        lengths = torch.as_tensor(lengths, dtype=torch.long).cpu()
        b, t, _ = features.shape
        if lengths.shape != (b,) or bool((lengths < UNIT).any()) or bool((lengths > t).any()) \
                or bool((lengths % UNIT != 0).any()):
            raise InputError("embed_motion", "bad motion lengths", field="lengths",
                             expected=f"{b} multiples of {UNIT} in [{UNIT}, {t}]",
                             found=str(lengths.tolist()))
        if t % UNIT:  # the two convs need T divisible by 4 to keep one output per unit; pad with zeros
            features = F.pad(features, (0, 0, 0, UNIT - t % UNIT))
            t = features.shape[1]
        dev = features.device
        frames = torch.arange(t, device=dev)[None, :]
        lens = lengths.to(dev)
        x = self.frame_net(features) * (frames < lens[:, None]).unsqueeze(-1).to(features.dtype)
        x = x.transpose(1, 2)  # [B, W, T]
        for i, conv in enumerate(self.down, 1):
            x = F.leaky_relu(conv(x), 0.2)
            # zero the steps past the clip: the next conv (or the GRU) then sees what it would see at a real
            # edge (its own zero padding), so padding never changes an embedding
            steps = torch.arange(x.shape[-1], device=dev)[None, :]
            x = x * (steps < (lens // (2 ** i))[:, None]).unsqueeze(1).to(x.dtype)
        units = lengths // UNIT
        packed = pack_padded_sequence(x.transpose(1, 2), units, batch_first=True, enforce_sorted=False)
        _, h = self.gru(packed)  # h [2, B, W]: last real step forward, first step backward
        return F.normalize(self.motion_out(torch.cat([h[0], h[1]], dim=-1)), dim=-1)

    def embed_text(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Frozen text-encoder output ``tokens [B, L, text_dim]``, ``mask [B, L]`` (True = real token)
        -> ``[B, embed_dim]`` unit vectors; masked-out tokens are never read."""
        cfg = self.cfg
        if tokens.dim() != 3 or tokens.shape[-1] != cfg.text_dim or tuple(mask.shape) != tuple(tokens.shape[:2]):
            raise InputError("embed_text", "text features have the wrong shape", field="tokens",
                             expected=f"tokens [B, L, {cfg.text_dim}] and mask [B, L]",
                             found=f"{tuple(tokens.shape)} and {tuple(mask.shape)}")
        m = mask.to(torch.bool)
        if not bool(m.any(dim=1).all()):
            raise InputError("embed_text", "a text has no real token", field="mask",
                             expected="at least one True per row", found="an all-False row")
        h = self.text_in(tokens) * m.unsqueeze(-1).to(tokens.dtype)
        mean = h.sum(1) / m.sum(1, keepdim=True).to(h.dtype)
        score = self.text_score(h).squeeze(-1).masked_fill(~m, float("-inf"))
        attn = (torch.softmax(score, dim=1).unsqueeze(-1) * h).sum(1)
        return F.normalize(self.text_out(torch.cat([mean, attn], dim=-1)), dim=-1)

    def contrastive_loss(self, text: torch.Tensor, motion: torch.Tensor,
                         same_text: torch.Tensor | None = None) -> torch.Tensor:
        """Symmetric InfoNCE over ``-|t_i - m_j|^2 / (2 tau)`` (the module docstring says why).

        ``same_text [B, B]`` marks pairs whose captions are identical: off the diagonal they are not
        negatives (a repeated caption would otherwise be pushed away from its own motion) and are left
        out of both softmaxes.
        """
        d2 = (text[:, None, :] - motion[None, :, :]).pow(2).sum(-1)
        logits = -d2 / (2.0 * self.cfg.temperature)
        if same_text is not None:
            off = same_text & ~torch.eye(len(text), dtype=torch.bool, device=text.device)
            logits = logits.masked_fill(off, float("-inf"))
        target = torch.arange(len(text), device=text.device)
        return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


# --------------------------------------------------------------------------------------------------
# high-level scorer: raw features and prompts in, numpy embeddings out; saved as safetensors + JSON

SCORER_KIND = "text-motion-evaluator"
_NORM = ("norm.mean", "norm.std")  # the feature statistics, stored beside the weights in one file


class MotionTextScorer:
    """The trained model with its feature statistics and its (frozen) text encoder.

    ``motion_embeddings`` takes *denormalised* ``(T, 263)`` clips (as generated or read from
    ``new_joint_vecs``), normalises them with ``mean``/``std`` (the HumanML3D ``Mean.npy``/``Std.npy`` the
    model was trained with) and cuts them with :func:`clip_length`. ``text_config`` is the
    :class:`~hyperlora_core.models.text.TextEncoderConfig` that rebuilds ``text_encoder`` on load (None:
    the caller must pass the encoder to :meth:`load`).
    """

    def __init__(self, model: TextMotionEvaluator, mean: np.ndarray, std: np.ndarray, text_encoder: Any, *,
                 text_config: Any = None, batch_size: int = 64):
        cfg = model.cfg
        mean = np.asarray(mean, dtype=np.float32).reshape(-1)
        std = np.asarray(std, dtype=np.float32).reshape(-1)
        if mean.shape != (cfg.feature_dim,) or std.shape != (cfg.feature_dim,) or not (std > 0).all() \
                or not np.isfinite(mean).all() or not np.isfinite(std).all():
            raise InputError("MotionTextScorer", "bad normalisation statistics", field="mean/std",
                             expected=f"finite ({cfg.feature_dim},) arrays, std > 0",
                             found=f"{mean.shape} and {std.shape}")
        if int(getattr(text_encoder, "dim", -1)) != cfg.text_dim:
            raise InputError("MotionTextScorer", "text encoder width does not match the evaluator", field="text_dim",
                             expected=str(cfg.text_dim), found=f"{getattr(text_encoder, 'dim', None)} "
                                                                f"({getattr(text_encoder, 'name', '?')})")
        self.model = model.eval()
        self.mean, self.std = mean, std
        self.text_encoder = text_encoder
        self.text_config = text_config
        self.batch_size = int(batch_size)

    @property
    def cfg(self) -> EvaluatorConfig:
        return self.model.cfg

    def motion_embeddings(self, motions: Sequence[np.ndarray]) -> np.ndarray:
        """Denormalised clips ``(T_i, 263)`` -> ``[N, embed_dim]`` float32 (in input order)."""
        x, lengths = pad_motions(motions, self.cfg)
        x = (x - torch.from_numpy(self.mean)) / torch.from_numpy(self.std)
        dev = next(self.model.parameters()).device
        out = []
        with torch.no_grad():
            for s in range(0, len(x), self.batch_size):
                ln = lengths[s:s + self.batch_size]
                out.append(self.model.embed_motion(x[s:s + self.batch_size, : int(ln.max())].to(dev), ln).cpu())
        return torch.cat(out).numpy().astype(np.float32)

    def text_embeddings(self, texts: Sequence[str]) -> np.ndarray:
        """Prompts -> ``[N, embed_dim]`` float32 (in input order)."""
        texts = list(texts)
        dev = next(self.model.parameters()).device
        out = []
        with torch.no_grad():
            for s in range(0, len(texts), self.batch_size):
                tokens, mask = self.text_encoder.encode(texts[s:s + self.batch_size])
                n = int(mask.sum(1).max())  # trailing padding is never read; dropping it is only faster
                out.append(self.model.embed_text(tokens[:, :n].to(dev), mask[:, :n].to(dev)).cpu())
        if not out:
            raise InputError("text_embeddings", "no texts given", expected="at least one prompt", found="0")
        return torch.cat(out).numpy().astype(np.float32)

    # ---- persistence ----------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike, name: str = "evaluator") -> str:
        """Write ``<name>.safetensors`` (weights + ``norm.mean``/``norm.std``) and ``<name>.json`` (kind,
        config, text encoder, sha256 of the safetensors bytes); return the sha256."""
        from hyperlora_core.models.tensor_file import save_tensor_file

        tensors = {k: v.detach().cpu() for k, v in self.model.state_dict().items()}
        tensors[_NORM[0]], tensors[_NORM[1]] = torch.from_numpy(self.mean), torch.from_numpy(self.std)
        tc = self.text_config
        doc = {"config": self.cfg.to_dict(),
               "text_encoder": {"name": getattr(self.text_encoder, "name", None), "dim": self.cfg.text_dim,
                                "config": tc.to_dict() if hasattr(tc, "to_dict") else tc}}
        return save_tensor_file(directory, name, SCORER_KIND, tensors, doc)

    @classmethod
    def load(cls, directory: str | os.PathLike, name: str = "evaluator", text_encoder: Any = None, *,
             device: str | torch.device = "cpu") -> "MotionTextScorer":
        """Rebuild a scorer written by :meth:`save`; the weights are checked against the recorded hash and
        loaded strictly. Without ``text_encoder`` the recorded text encoder config is loaded."""
        from hyperlora_core.models.checkpoint import load_state_dict_strict
        from hyperlora_core.models.tensor_file import load_tensor_file, tensor_file_paths

        meta_path, weights = tensor_file_paths(directory, name)
        state, meta = load_tensor_file(directory, name, SCORER_KIND, what="evaluator",
                                       writer="MotionTextScorer.save", kind_problem="not a text-motion evaluator")
        cfg = EvaluatorConfig.from_dict(meta.get("config", {}))
        missing = [k for k in _NORM if k not in state]
        if missing:
            raise InputError(str(weights), "normalisation statistics missing", field=missing[0],
                             expected=f"a ({cfg.feature_dim},) tensor", found="no such key")
        mean, std = (state.pop(k).numpy() for k in _NORM)
        model = load_state_dict_strict(TextMotionEvaluator(cfg), state, str(weights), "text-motion evaluator")
        tmeta = meta.get("text_encoder") or {}
        text_config = tmeta.get("config")
        if text_encoder is None:
            if not text_config:
                raise InputError(str(meta_path), "no text encoder config recorded", field="text_encoder.config",
                                 expected="a TextEncoderConfig, or pass text_encoder= to load", found="null")
            from hyperlora_core.models.text import TextEncoderConfig, load_text_encoder

            text_encoder = load_text_encoder(TextEncoderConfig.from_dict(text_config), device=device)
        if tmeta.get("name") is not None and getattr(text_encoder, "name", None) != tmeta["name"]:
            raise InputError(str(meta_path), "a different text encoder than the evaluator was trained with",
                             field="text_encoder.name", expected=repr(tmeta["name"]),
                             found=repr(getattr(text_encoder, "name", None)))
        return cls(model.to(device), mean, std, text_encoder, text_config=text_config)
