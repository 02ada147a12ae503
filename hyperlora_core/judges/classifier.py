"""SMooDi's style classifier, the judge of SRA (style recognition accuracy; HyperLoRA paper Table 1, docs/design.md §6).

Architecture, confirmed from ``neu-vi/SMooDi`` ``mld/models/architectures/mld_style_encoder.py``
(``class StyleClassification``): a ``Linear(263 -> 256)`` embedding of every frame; two learned global
tokens (``global_motion_token``, shape ``(2, 256)``) put in front of the frames; learned absolute
positions added to the whole ``[tokens; frames]`` sequence; a post-LayerNorm transformer encoder
(6 layers, 4 heads, ff 1024, dropout 0.1, GELU; ``mld/models/operator/cross_attention.py``
``TransformerEncoderLayer``, whose ``forward_post`` is exactly ``torch.nn.TransformerEncoderLayer``
with ``norm_first=False``) followed by a final ``LayerNorm``; padded frames are masked as keys;
``Linear(256 -> C)`` on the output of token 0. Inputs are features normalised with the dataset's
Mean/Std (SMooDi feeds the decoder's normalised output, ``mld/models/modeltype/mld.py`` ``t2m_eval``).

:meth:`StyleClassifier.predict` scores clips of any length: a clip is cut into windows of at most
``max_frames`` frames (:func:`~hyperlora_core.data.style100.windows`, the last window aligned to the
clip's end) and the clip's probabilities are the mean of its windows' softmax outputs.

:func:`~hyperlora_core.judges.smoodi.load_smoodi_classifier` reads SMooDi's published checkpoint into
this module; our own weights are written by :func:`save_classifier` as safetensors plus JSON (config, class names, sha256) and read by
:func:`load_classifier`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn as nn

from ..data.style100 import windows
from ..errors import InputError
from ..typed_config import TypedConfig, positive_ints
from ..models.checkpoint import load_state_dict_strict
from ..models.layers import sinusoid
from ..models.tensor_file import load_tensor_file, save_tensor_file, tensor_file_paths

__all__ = [
    "StyleClassifierConfig", "StyleClassifier", "TrainedStyleClassifier", "CLASSIFIER_NAME", "save_classifier",
    "load_classifier",
]

_POSITIONS = ("learned", "sinusoid")
CLASSIFIER_NAME = "style_classifier"  # the file stem the shipped and trained classifiers are saved under


@dataclass(frozen=True)
class StyleClassifierConfig(TypedConfig):
    """Sizes of the style classifier; the defaults are SMooDi's (``StyleClassification(nclasses=100)``).

    ``pos_len`` is the length of the learned position table: 500 rows in SMooDi
    (``PositionEmbeddingLearned1D(max_len=500)`` of MLD, which SMooDi builds on), so a checkpoint loads
    only with 500; sequences are ``num_tokens + frames`` long. ``max_frames`` is the window length
    :meth:`StyleClassifier.predict` cuts clips into (196, HumanML3D's longest padded clip).
    """

    num_classes: int = 100
    input_dim: int = 263
    width: int = 256
    num_tokens: int = 2
    n_layers: int = 6
    n_heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    position: str = "learned"
    pos_len: int = 500
    max_frames: int = 196

    def __post_init__(self) -> None:
        positive_ints(self, "num_classes", "input_dim", "width", "num_tokens", "n_layers", "n_heads", "ff_dim",
                      "pos_len", "max_frames")
        checks = (
            (self.width % self.n_heads == 0, "width", f"a multiple of n_heads={self.n_heads}", self.width),
            (isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0, "dropout", "in [0, 1)",
             self.dropout),
            (self.position in _POSITIONS, "position", f"one of {_POSITIONS}", self.position),
            (self.pos_len >= self.num_tokens + self.max_frames, "pos_len",
             f">= num_tokens + max_frames = {self.num_tokens + self.max_frames}", self.pos_len),
        )
        for ok, name, expected, found in checks:
            if not ok:
                raise InputError("StyleClassifierConfig", "invalid classifier config value", field=name,
                                 expected=expected, found=repr(found))

    @classmethod
    def small(cls, num_classes: int) -> "StyleClassifierConfig":
        """Same structure at sizes a 2-core CPU trains in seconds (tests, the embedded corpus)."""
        return cls(num_classes=num_classes, width=64, n_layers=2, n_heads=4, ff_dim=128, pos_len=200)



class StyleClassifier(nn.Module):
    """SMooDi's style classifier: ``forward(features [B, T, 263], mask [B, T]) -> logits [B, C]``.

    ``features`` are normalised with the Mean/Std the classifier was trained with; ``mask`` is True
    on real frames (None: every frame is real). Our key names differ from SMooDi's (see
    ``SMOODI_KEY_MAP``); the encoder's ``encoder.layers.<i>.*`` / ``encoder.norm.*`` are the same.
    """

    def __init__(self, cfg: StyleClassifierConfig):
        super().__init__()
        self.cfg = cfg
        self.frame_embed = nn.Linear(cfg.input_dim, cfg.width)
        self.global_tokens = nn.Parameter(torch.randn(cfg.num_tokens, cfg.width))  # SMooDi: torch.randn
        if cfg.position == "learned":
            # MLD's PositionEmbeddingLearned1D initialises uniform in [0, 1); kept so training from
            # scratch starts where SMooDi's did
            self.pos_embed = nn.Parameter(torch.rand(cfg.pos_len, cfg.width))
        else:
            self.register_buffer("pos_table", sinusoid(torch.arange(cfg.pos_len), cfg.width), persistent=False)
        layer = nn.TransformerEncoderLayer(cfg.width, cfg.n_heads, cfg.ff_dim, cfg.dropout, activation="gelu",
                                           batch_first=True, norm_first=False)
        # nested tensors would change nothing we read (token 0) but warn and differ between train/eval
        self.encoder = nn.TransformerEncoder(layer, cfg.n_layers, norm=nn.LayerNorm(cfg.width),
                                             enable_nested_tensor=False)
        self.head = nn.Linear(cfg.width, cfg.num_classes)

    def _positions(self) -> torch.Tensor:
        return self.pos_embed if self.cfg.position == "learned" else self.pos_table

    def encode(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """The encoder output of global token 0, ``[B, width]`` (SMooDi's ``stage="Encode"``)."""
        if features.ndim != 3 or features.shape[-1] != self.cfg.input_dim:
            raise InputError("features", "style classifier input has the wrong shape",
                             expected=f"[B, T, {self.cfg.input_dim}]", found=str(tuple(features.shape)))
        b, t, _ = features.shape
        n = self.cfg.num_tokens + t
        if n > self.cfg.pos_len:
            raise InputError("features", "clip longer than the position table",
                             expected=f"T <= {self.cfg.pos_len - self.cfg.num_tokens} (cut it with predict)",
                             found=f"T = {t}")
        if mask is None:
            mask = torch.ones(b, t, dtype=torch.bool, device=features.device)
        elif mask.shape != (b, t):
            raise InputError("mask", "mask must match the features", expected=f"[{b}, {t}]", found=str(tuple(mask.shape)))
        x = self.frame_embed(features.to(self.frame_embed.weight.dtype))
        tokens = self.global_tokens.unsqueeze(0).expand(b, -1, -1)
        x = torch.cat([tokens, x], dim=1) + self._positions()[:n].unsqueeze(0)
        keep = torch.cat([torch.ones(b, self.cfg.num_tokens, dtype=torch.bool, device=mask.device), mask.bool()], 1)
        return self.encoder(x, src_key_padding_mask=~keep)[:, 0]

    def forward(self, features: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.encode(features, mask))

    @torch.no_grad()
    def predict(self, features_list: Sequence[np.ndarray], mean: np.ndarray, std: np.ndarray,
                batch_size: int = 64) -> np.ndarray:
        """Class probabilities ``(N, C)`` for N raw (unnormalised) ``(T, 263)`` clips.

        Each clip is normalised with ``mean``/``std``, cut into windows of ``max_frames`` frames
        (the last one aligned to the end; a shorter clip is one window) and scored in eval mode; the
        clip's row is the mean of its windows' softmax probabilities.
        """
        mean_t, std_t = _stats(mean, std, self.cfg.input_dim)
        cut: list[np.ndarray] = []
        owner: list[int] = []
        for i, clip in enumerate(features_list):
            arr = np.asarray(clip, dtype=np.float32)
            if arr.ndim != 2 or arr.shape[1] != self.cfg.input_dim or arr.shape[0] < 1:
                raise InputError(f"features_list[{i}]", "clip has the wrong shape",
                                 expected=f"(T >= 1, {self.cfg.input_dim})", found=str(arr.shape))
            if not np.isfinite(arr).all():
                raise InputError(f"features_list[{i}]", "clip contains NaN or inf")
            norm = (arr - mean_t) / std_t
            for w in windows(norm, self.cfg.max_frames):
                cut.append(w)
                owner.append(i)
        was_training = self.training
        self.eval()
        device = self.head.weight.device
        probs = np.zeros((len(features_list), self.cfg.num_classes), dtype=np.float64)
        counts = np.zeros(len(features_list), dtype=np.float64)
        for s in range(0, len(cut), batch_size):
            x, m = pad_batch(cut[s:s + batch_size], device)
            p = torch.softmax(self(x, m).float(), dim=-1).cpu().numpy()
            for row, i in zip(p, owner[s:s + batch_size]):
                probs[i] += row
                counts[i] += 1
        self.train(was_training)
        return (probs / np.maximum(counts, 1)[:, None]).astype(np.float32)


def pad_batch(clips: Sequence[np.ndarray], device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """Zero-pad ``(T_i, D)`` arrays to ``[B, max T, D]`` with a ``[B, max T]`` mask of real frames."""
    t = max(len(c) for c in clips)
    x = np.zeros((len(clips), t, clips[0].shape[1]), dtype=np.float32)
    m = np.zeros((len(clips), t), dtype=bool)
    for i, c in enumerate(clips):
        x[i, :len(c)] = c
        m[i, :len(c)] = True
    return torch.from_numpy(x).to(device), torch.from_numpy(m).to(device)


def _stats(mean, std, dim: int) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name, v in (("mean", mean), ("std", std)):
        arr = np.asarray(v, dtype=np.float32)
        if arr.shape != (dim,) or not np.isfinite(arr).all():
            raise InputError(name, "bad normalisation statistics", expected=f"finite ({dim},)", found=str(arr.shape))
        out.append(arr)
    if (out[1] <= 0).any():
        raise InputError("std", "bad normalisation statistics: std must be > 0",
                         found=f"{int((out[1] <= 0).sum())} values <= 0")
    return out[0], out[1]


# ---- our own weights ------------------------------------------------------------------------------
_KIND = CLASSIFIER_NAME
_NORM = ("norm.mean", "norm.std")
_MODEL = "model."


@dataclass
class TrainedStyleClassifier:
    """A classifier with what it needs to be used: the Mean/Std its inputs are normalised with and the
    style name of each class index (label order)."""

    model: StyleClassifier
    mean: np.ndarray
    std: np.ndarray
    classes: list[str]

    def __post_init__(self) -> None:
        self.mean, self.std = _stats(self.mean, self.std, self.model.cfg.input_dim)
        if len(self.classes) != self.model.cfg.num_classes:
            raise InputError("classes", "one style name per class", expected=str(self.model.cfg.num_classes),
                             found=str(len(self.classes)))

    def predict(self, features_list: Sequence[np.ndarray], batch_size: int = 64) -> np.ndarray:
        """Probabilities ``(N, C)`` for raw clips (see :meth:`StyleClassifier.predict`)."""
        return self.model.predict(features_list, self.mean, self.std, batch_size)


def save_classifier(clf: TrainedStyleClassifier, directory: str | os.PathLike, name: str = _KIND) -> str:
    """Write ``<name>.safetensors`` (``model.*`` weights, ``norm.mean``, ``norm.std``) and ``<name>.json``
    (kind, config, class names, sha256 of the safetensors bytes); return the sha256."""
    tensors = {_MODEL + k: v for k, v in clf.model.state_dict().items()}
    tensors[_NORM[0]], tensors[_NORM[1]] = torch.from_numpy(clf.mean), torch.from_numpy(clf.std)
    return save_tensor_file(directory, name, _KIND, tensors,
                            {"config": clf.model.cfg.to_dict(), "classes": list(clf.classes)})


def load_classifier(directory: str | os.PathLike, name: str = _KIND) -> TrainedStyleClassifier:
    """Read what :func:`save_classifier` wrote; the weights' hash must match the JSON's (eval mode)."""
    meta_path, weights = tensor_file_paths(directory, name)
    tensors, meta = load_tensor_file(directory, name, _KIND, what="classifier", writer="save_classifier")
    classes = meta.get("classes")
    if not isinstance(classes, list) or not all(isinstance(c, str) for c in classes):
        raise InputError(str(meta_path), "class names missing", field="classes", expected="a list of style names",
                         found=type(classes).__name__)
    model = StyleClassifier(StyleClassifierConfig.from_dict(meta.get("config", {})))
    missing = [k for k in _NORM if k not in tensors]
    if missing:
        raise InputError(str(weights), "normalisation statistics missing", field=missing[0],
                         expected="a (263,) tensor", found="no such key")
    state = {k[len(_MODEL):]: v for k, v in tensors.items() if k.startswith(_MODEL)}
    unknown = sorted(k for k in tensors if not k.startswith(_MODEL) and k not in _NORM)
    if unknown:
        raise InputError(str(weights), "unexpected tensors in a classifier file", field=unknown[0],
                         expected="model.* or norm.mean/norm.std", found=str(unknown[:5]))
    load_state_dict_strict(model, state, str(weights)).eval()
    return TrainedStyleClassifier(model, tensors[_NORM[0]].numpy(), tensors[_NORM[1]].numpy(), classes)
