"""Per-prompt cache (memory LRU + optional on-disk safetensors) around any text encoder, see ``text.py``."""
from __future__ import annotations

import hashlib
import json
import os
import threading
from collections import OrderedDict
from pathlib import Path

import torch

from hyperlora_core.errors import InputError
from hyperlora_core.fileio import atomic_write

from .text_config import TextEncoder, check_texts


class CachedTextEncoder:
    """Per-prompt cache around a text encoder: each distinct prompt is encoded once.

    In memory: an LRU of at most ``max_items`` prompts (0 disables it), holding only the real tokens
    when the padding is zero. On disk (``cache_dir``): one safetensors file per prompt, named by
    sha256 of (encoder name, weights id, max_tokens, prompt), written atomically so several processes
    may share the directory; an unreadable or mismatching file is re-encoded and replaced. A disk cache
    needs ``inner.weights_id`` (both real encoders have it). Results are exactly what ``inner`` returned
    for that prompt; for a batch mixing cached and new prompts, the new ones are encoded together in
    one ``inner.encode`` call (equal to encoding them in any other batch up to float rounding).
    """

    def __init__(self, inner: TextEncoder, max_items: int = 4096, cache_dir: str | os.PathLike | None = None):
        if isinstance(max_items, bool) or not isinstance(max_items, int) or max_items < 0:
            raise ValueError(f"max_items must be an int >= 0, got {max_items!r}")
        self.inner = inner
        self.name = inner.name
        self.dim = int(inner.dim)
        self.max_tokens = int(inner.max_tokens)
        self.max_items = max_items
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self._weights_id: str | None = None
        if self.cache_dir is not None:
            wid = getattr(inner, "weights_id", None)
            if not isinstance(wid, str) or not wid:
                raise TypeError(f"an on-disk text cache needs inner.weights_id (a str); {type(inner).__name__} has none")
            self._weights_id = wid
            try:
                self.cache_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise InputError(str(cache_dir), "cannot create the text cache directory",
                                 expected="a writable directory", found=f"{type(e).__name__}: {e}") from None
        self._lru: OrderedDict[str, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0        # served from memory
        self.disk_hits = 0   # served from cache_dir
        self.misses = 0      # encoded by inner

    @property
    def weights_id(self) -> str | None:
        return getattr(self.inner, "weights_id", None)

    def cache_info(self) -> dict[str, int]:
        return {"hits": self.hits, "disk_hits": self.disk_hits, "misses": self.misses, "size": len(self._lru)}

    def clear(self) -> None:
        """Forget the in-memory entries (the disk cache is left as it is)."""
        with self._lock:
            self._lru.clear()

    # entries: (stored tokens [n or L, dim], mask [L]); n < L means rows n.. are zero padding
    def _compact(self, tok: torch.Tensor, msk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = int(msk.sum())
        if bool(msk[:n].all()) and not bool(tok[n:].any()):
            return tok[:n].clone(), msk.clone()
        return tok.clone(), msk.clone()

    def _expand(self, entry, out_tok: torch.Tensor, out_msk: torch.Tensor) -> None:
        tok, msk = entry
        out_tok[: tok.shape[0]] = tok
        out_msk[:] = msk

    def _key(self, text: str) -> str:
        payload = json.dumps([self.name, self._weights_id, self.max_tokens, text], ensure_ascii=False)
        return hashlib.sha256(payload.encode("utf-8")).hexdigest()

    def _disk_path(self, text: str) -> Path:
        key = self._key(text)
        return self.cache_dir / key[:2] / f"{key}.safetensors"

    def _disk_get(self, text: str):
        from safetensors import safe_open

        f = self._disk_path(text)
        if not f.is_file():
            return None
        try:
            with safe_open(str(f), framework="pt") as fh:
                meta = fh.metadata() or {}
                tok, msk = fh.get_tensor("tokens"), fh.get_tensor("mask")
        except Exception:
            return None
        ok = (meta.get("prompt") == text and meta.get("encoder") == self.name
              and meta.get("weights_id") == self._weights_id and tok.dtype == torch.float32
              and msk.dtype == torch.bool and tuple(msk.shape) == (self.max_tokens,)
              and tok.dim() == 2 and tok.shape[1] == self.dim and tok.shape[0] <= self.max_tokens)
        return (tok, msk) if ok else None

    def _disk_put(self, text: str, entry) -> None:
        from safetensors.torch import save

        meta = {"prompt": text, "encoder": self.name, "weights_id": self._weights_id,
                "max_tokens": str(self.max_tokens), "format": "hyperlora-text-cache/1"}
        atomic_write(self._disk_path(text), save({"tokens": entry[0].contiguous(), "mask": entry[1].contiguous()},
                                                 metadata=meta), problem="cannot write text-cache entry")

    def _remember(self, text: str, entry) -> None:
        if self.max_items == 0:
            return
        with self._lock:
            self._lru[text] = entry
            self._lru.move_to_end(text)
            while len(self._lru) > self.max_items:
                self._lru.popitem(last=False)

    def encode(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        texts = check_texts(texts)
        found: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        with self._lock:
            for t in dict.fromkeys(texts):
                e = self._lru.get(t)
                if e is not None:
                    self._lru.move_to_end(t)
                    found[t] = e
                    self.hits += 1
        todo = [t for t in dict.fromkeys(texts) if t not in found]
        if todo and self.cache_dir is not None:
            still = []
            for t in todo:
                e = self._disk_get(t)
                if e is None:
                    still.append(t)
                else:
                    found[t] = e
                    self.disk_hits += 1
                    self._remember(t, e)
            todo = still
        if todo:
            tok, msk = self.inner.encode(todo)
            if tuple(tok.shape) != (len(todo), self.max_tokens, self.dim) or tuple(msk.shape) != (len(todo), self.max_tokens):
                raise RuntimeError(f"{type(self.inner).__name__}.encode returned {tuple(tok.shape)}/{tuple(msk.shape)}, "
                                   f"expected ({len(todo)}, {self.max_tokens}, {self.dim})")
            for i, t in enumerate(todo):
                e = self._compact(tok[i].float(), msk[i].bool())
                found[t] = e
                self.misses += 1
                self._remember(t, e)
                if self.cache_dir is not None:
                    self._disk_put(t, e)
        out_tok = torch.zeros(len(texts), self.max_tokens, self.dim, dtype=torch.float32)
        out_msk = torch.zeros(len(texts), self.max_tokens, dtype=torch.bool)
        for i, t in enumerate(texts):
            self._expand(found[t], out_tok[i], out_msk[i])
        return out_tok, out_msk

    def __repr__(self) -> str:
        return f"CachedTextEncoder({self.inner!r}, max_items={self.max_items}, cache_dir={self.cache_dir})"
