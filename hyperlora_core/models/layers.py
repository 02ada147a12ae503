"""Denoiser layers (docs/design.md §4; SALAD's ``models/denoiser/{model,transformer}.py``, names kept).

* :class:`STTransformerLayer` -- pre-LayerNorm temporal self-attention (per latent joint, across
  frames; padded frames are not keys) -> skeletal self-attention (per frame, across the 7 joints) ->
  cross-attention of every latent token to the text tokens (padded tokens are not keys) -> FFN. Each
  sub-block's output is FiLM-modulated, ``out * (scale + 1) + shift``, then added to the residual.
  Attribute names (``temp_attn``/``temp_norm``, ``skel_*``, ``cross_attn``/``cross_src_norm`` (on the
  motion tokens)/``cross_tgt_norm`` (on the text), ``ffn_linear1/2``/``ffn_norm``, ``<x>_film``) are
  SALAD's published keys.
* :class:`SkipTransformer` -- ``input_blocks`` (n-1)/2, ``middle_block``, ``output_blocks`` (n-1)/2, each
  output block fed ``skip_blocks[i](cat(x, skip))`` with ``Linear(2W -> W)``.
* :class:`TimestepEmbedding`, :class:`PositionalEmbedding`, :class:`InputProcess`, :class:`OutputProcess`.

FiLM order (the contract's "fixed documented order", see :func:`film_names`): layers in forward order
``input_blocks.0 .. input_blocks.k, middle_block, output_blocks.0 .. output_blocks.k``; inside a layer in
application order ``temp, skel, cross, ffn``. ``films [B, F, 2W]`` row b column f drives generator f.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .attention import MultiheadAttention, rotary_tables
from .config import FILMS_PER_LAYER, DenoiserConfig
from .film import DenseFiLM, featurewise_affine

__all__ = ["FILM_KINDS", "film_names", "layer_names", "sinusoid", "TimestepEmbedding", "PositionalEmbedding",
           "InputProcess", "OutputProcess", "STTransformerLayer", "SkipTransformer"]

FILM_KINDS = ("temp", "skel", "cross", "ffn")  # application order inside a layer


def layer_names(n_layers: int) -> list[str]:
    """Module paths (relative to the denoiser) of the layers in forward order."""
    half = (n_layers - 1) // 2
    return ([f"transformer.input_blocks.{i}" for i in range(half)] + ["transformer.middle_block"]
            + [f"transformer.output_blocks.{i}" for i in range(half)])


def film_names(n_layers: int) -> list[str]:
    """Module paths of the FiLM generators in the contract's order, e.g.
    ``transformer.input_blocks.0.temp_film`` (the adapter key prefix, less ``denoiser.``)."""
    return [f"{layer}.{kind}_film" for layer in layer_names(n_layers) for kind in FILM_KINDS]


def sinusoid(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer sinusoid table: ``[..., dim]`` with sin on even and cos on odd channels,
    frequencies ``10000^(-2i/dim)``."""
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32, device=positions.device)
                    * (-math.log(10000.0) / dim))
    ang = positions.to(torch.float32)[..., None] * div
    return torch.stack([ang.sin(), ang.cos()], dim=-1).flatten(-2)


class TimestepEmbedding(nn.Module):
    """SALAD's timestep embedding (docs/design.md §4): a ``freq_dim``-wide sinusoid of t, cosine half
    first then sine, frequencies ``10000^(-i/half)`` (GLIDE's layout), then ``mlp = Linear(freq_dim, W),
    SiLU, Linear(W, W)`` -> e_t ``[B, W]``. Keys ``timestep_emb.mlp.{0,2}.*``, first weight ``[W, 256]``,
    as in the reference's ``salad/models/denoiser/embedding.py``.
    """

    def __init__(self, width: int, freq_dim: int = 256):
        super().__init__()
        self.freq_dim = freq_dim
        self.mlp = nn.Sequential(nn.Linear(freq_dim, width), nn.SiLU(), nn.Linear(width, width))

    @staticmethod
    def frequencies(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
        """``[N] -> [N, dim]``: cos(t·f_i) for i < dim/2, then sin(t·f_i); a zero column pads odd dims."""
        half = dim // 2
        freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
        args = t.reshape(-1).to(torch.float32)[:, None] * freqs[None]
        emb = torch.cat([args.cos(), args.sin()], dim=-1)
        if dim % 2:
            emb = torch.cat([emb, torch.zeros_like(emb[:, :1])], dim=-1)
        return emb

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.frequencies(t, self.freq_dim).to(self.mlp[0].weight.dtype))


class PositionalEmbedding(nn.Module):
    """Adds a sinusoid over the flattened token index (t * J + j), then dropout -- as SALAD's
    denoiser does on ``x.reshape(B, T*J, W)``. Parameter-free; the table is recomputed per call (a
    few hundred rows), so no buffer enters the state dict. The layout equals SALAD's ``pos_emb.pe`` buffer
    (``salad/models/denoiser/embedding.py``: sin on even, cos on odd channels, frequencies 10000^(-2i/W));
    a real checkpoint's table is checked against ours and dropped (``checkpoint.py``)."""

    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.width = width
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pe = sinusoid(torch.arange(x.shape[1], device=x.device), self.width).to(x.dtype)
        return self.dropout(x + pe)


class InputProcess(nn.Module):
    """Per latent token D -> W: ``layers = Linear, ReLU, Linear``."""

    def __init__(self, in_features: int, width: int):
        super().__init__()
        self.layers = nn.Sequential(nn.Linear(in_features, width), nn.ReLU(), nn.Linear(width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class OutputProcess(nn.Module):
    """Per token W -> D: ``layers = LayerNorm, Linear, ReLU, Linear``."""

    def __init__(self, width: int, out_features: int):
        super().__init__()
        self.layers = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.ReLU(),
                                    nn.Linear(width, out_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class STTransformerLayer(nn.Module):
    """One skeleto-temporal transformer layer with four FiLM generators (docs/design.md §4)."""

    def __init__(self, cfg: DenoiserConfig):
        super().__init__()
        w, h, p = cfg.width, cfg.n_heads, cfg.dropout
        self.skel_attn = MultiheadAttention(w, h, p)
        self.skel_norm = nn.LayerNorm(w)
        self.skel_dropout = nn.Dropout(p)
        self.temp_attn = MultiheadAttention(w, h, p)
        self.temp_norm = nn.LayerNorm(w)
        self.temp_dropout = nn.Dropout(p)
        self.cross_attn = MultiheadAttention(w, h, p)
        self.cross_src_norm = nn.LayerNorm(w)
        self.cross_tgt_norm = nn.LayerNorm(w)
        self.cross_dropout = nn.Dropout(p)
        self.ffn_linear1 = nn.Linear(w, cfg.ff_dim)
        self.ffn_linear2 = nn.Linear(cfg.ff_dim, w)
        self.ffn_norm = nn.LayerNorm(w)
        self.ffn_dropout = nn.Dropout(p)
        self.act = F.relu if cfg.activation == "relu" else F.gelu
        self.skel_film = DenseFiLM(w)
        self.temp_film = DenseFiLM(w)
        self.cross_film = DenseFiLM(w)
        self.ffn_film = DenseFiLM(w)
        self.temporal_rope = cfg.temporal_rope
        self.head_dim = w // h

    def films(self) -> list[DenseFiLM]:
        """This layer's generators in ``FILM_KINDS`` order."""
        return [self.temp_film, self.skel_film, self.cross_film, self.ffn_film]

    def forward(self, x: torch.Tensor, memory: torch.Tensor, films: torch.Tensor,
                temp_mask: torch.Tensor | None = None, memory_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``x [B,T,J,W]``, ``memory [B,L,W]``, ``films [B,4,2W]`` (FILM_KINDS order),
        ``temp_mask [B*J, T]`` and ``memory_mask [B, L]`` (True = real)."""
        b, t, j, w = x.shape
        film_temp, film_skel, film_cross, film_ffn = films.unbind(dim=1)

        h = self.temp_norm(x.transpose(1, 2).reshape(b * j, t, w))
        rotary = rotary_tables(t, self.head_dim, h.device, h.dtype) if self.temporal_rope else None
        h = self.temp_dropout(self.temp_attn(h, h, h, key_mask=temp_mask, rotary=rotary))
        x = x + featurewise_affine(h.reshape(b, j, t, w).transpose(1, 2), film_temp)

        h = self.skel_norm(x.reshape(b * t, j, w))
        h = self.skel_dropout(self.skel_attn(h, h, h))
        x = x + featurewise_affine(h.reshape(b, t, j, w), film_skel)

        h = self.cross_src_norm(x.reshape(b, t * j, w))
        mem = self.cross_tgt_norm(memory)
        h = self.cross_dropout(self.cross_attn(h, mem, mem, key_mask=memory_mask))
        x = x + featurewise_affine(h.reshape(b, t, j, w), film_cross)

        h = self.ffn_dropout(self.ffn_linear2(self.act(self.ffn_linear1(self.ffn_norm(x)))))
        return x + featurewise_affine(h, film_ffn)


class SkipTransformer(nn.Module):
    """U-Net-like stack: input blocks, a middle block, output blocks with ``Linear(2W -> W)`` skips."""

    def __init__(self, cfg: DenoiserConfig):
        super().__init__()
        half = (cfg.n_layers - 1) // 2
        self.input_blocks = nn.ModuleList([STTransformerLayer(cfg) for _ in range(half)])
        self.middle_block = STTransformerLayer(cfg)
        self.output_blocks = nn.ModuleList([STTransformerLayer(cfg) for _ in range(half)])
        self.skip_blocks = nn.ModuleList([nn.Linear(2 * cfg.width, cfg.width) for _ in range(half)])

    def layers(self) -> list[STTransformerLayer]:
        return [*self.input_blocks, self.middle_block, *self.output_blocks]

    def forward(self, x: torch.Tensor, memory: torch.Tensor, films: torch.Tensor,
                temp_mask: torch.Tensor | None = None, memory_mask: torch.Tensor | None = None) -> torch.Tensor:
        k = FILMS_PER_LAYER
        idx = 0
        skips = []
        for block in self.input_blocks:
            x = block(x, memory, films[:, idx:idx + k], temp_mask, memory_mask)
            skips.append(x)
            idx += k
        x = self.middle_block(x, memory, films[:, idx:idx + k], temp_mask, memory_mask)
        idx += k
        for block, skip in zip(self.output_blocks, self.skip_blocks):
            x = skip(torch.cat([x, skips.pop()], dim=-1))
            x = block(x, memory, films[:, idx:idx + k], temp_mask, memory_mask)
            idx += k
        return x
