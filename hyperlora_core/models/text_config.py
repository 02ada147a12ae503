"""What a text encoder is to the rest of the package: the :class:`TextEncoder` protocol and its config.

Kept apart from the encoders (``text_hf``, ``text_cache``) so that ``models/config.py`` and the cache can
import them without importing transformers.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch

from hyperlora_core.errors import InputError
from hyperlora_core.typed_config import TypedConfig

__all__ = ["TextEncoder", "TextEncoderConfig", "check_texts"]

_KINDS = ("minilm", "clip")


def check_texts(texts) -> list[str]:
    """``texts`` as a list of str; a bare str or a non-str item is a TypeError (a caller's bug, not bad input)."""
    if isinstance(texts, str):
        raise TypeError("encode() takes a list of prompts, not a single str (wrap it: [text])")
    texts = list(texts)
    bad = [i for i, t in enumerate(texts) if not isinstance(t, str)]
    if bad:
        raise TypeError(f"encode() prompts must be str; item {bad[0]} is {type(texts[bad[0]]).__name__}")
    return texts


@runtime_checkable
class TextEncoder(Protocol):
    """What the denoiser, sampler and training loop need from a text encoder."""

    name: str
    dim: int
    max_tokens: int

    def encode(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """``texts`` -> (tokens ``[B, max_tokens, dim]`` float32, mask ``[B, max_tokens]`` bool)."""
        ...


@dataclass(frozen=True)
class TextEncoderConfig(TypedConfig):
    """Which text encoder a model uses.

    ``kind`` "minilm" (offline default; ``path`` optional, a local BERT-type directory overriding the
    packaged weights) or "clip" (``path``: a local CLIP directory, needed by :func:`load_text_encoder`
    but not here, so a config may name the kind before the weights are placed). ``max_tokens`` is the padded
    length L. ``cache_dir`` adds an on-disk per-prompt cache. ``dim``, when set, is the feature width the
    model expects (384 MiniLM, 512 CLIP ViT-B/32); loading checks the encoder against it.
    """

    kind: str = "minilm"
    path: str | None = None
    max_tokens: int = 77
    cache_dir: str | None = None
    dim: int | None = None

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> InputError:
            return InputError("TextEncoderConfig", "invalid text encoder config value", field=name,
                              expected=expected, found=repr(getattr(self, name)))

        if self.kind not in _KINDS:
            raise bad("kind", " or ".join(repr(k) for k in _KINDS))
        if isinstance(self.max_tokens, bool) or not isinstance(self.max_tokens, int) or self.max_tokens < 2:
            raise bad("max_tokens", "an int >= 2")
        for name in ("path", "cache_dir"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), str):
                raise bad(name, "None or a str")
        if self.dim is not None and (isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim < 1):
            raise bad("dim", "None or a positive int")


