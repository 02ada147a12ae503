"""Multi-head attention with SALAD's parameter names (``Wq``, ``Wk``, ``Wv``, ``Wo``; docs/design.md §4).

The reference computes ``softmax(q kᵀ / sqrt(d_head))`` with padded keys filled by -1e9; we call
``scaled_dot_product_attention`` with a boolean key mask, which is the same function to float
precision whenever a query has at least one real key (always: every clip has a frame, every prompt
its special tokens) and is faster on CPU.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["MultiheadAttention", "rotary_tables", "ROPE_BASE"]

# Frequencies base^(-2i/d_head) of the rotary embedding. 100 rather than the usual 10,000: a clip has at most 49
# latent frames, and with 10,000 and 12-wide heads only 2 of 6 frequency pairs would turn by a radian over them;
# with 100 the periods run from 6.3 frames (about one gait cycle) to ~300.
ROPE_BASE = 100.0


def rotary_tables(length: int, head_dim: int, device=None, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """(cos, sin) ``[length, head_dim / 2]`` of the angles position · ROPE_BASE^(-2i / head_dim)."""
    freq = ROPE_BASE ** (-torch.arange(0, head_dim, 2, dtype=torch.float64) / head_dim)
    ang = torch.arange(length, dtype=torch.float64)[:, None] * freq[None]
    return ang.cos().to(device=device, dtype=dtype), ang.sin().to(device=device, dtype=dtype)


def _rotate(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate each (even, odd) channel pair of ``x [N, H, S, d]`` by its position's angle."""
    even, odd = x[..., 0::2], x[..., 1::2]
    return torch.stack([even * cos - odd * sin, even * sin + odd * cos], dim=-1).flatten(-2)


class MultiheadAttention(nn.Module):
    def __init__(self, d_model: int, n_heads: int, dropout: float = 0.0):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model {d_model} is not divisible by n_heads {n_heads}")
        self.Wq = nn.Linear(d_model, d_model)
        self.Wk = nn.Linear(d_model, d_model)
        self.Wv = nn.Linear(d_model, d_model)
        self.Wo = nn.Linear(d_model, d_model)
        self.n_heads = n_heads
        self.head_dim = d_model // n_heads
        self.dropout = dropout

    def forward(self, query: torch.Tensor, key: torch.Tensor, value: torch.Tensor,
                key_mask: torch.Tensor | None = None,
                rotary: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """``query [N, S_q, D]``, ``key``/``value [N, S_k, D]``, ``key_mask [N, S_k]`` bool
        (True = the key takes part; None = all do) -> ``[N, S_q, D]``. ``rotary`` = :func:`rotary_tables` of
        the sequence (self-attention, S_q = S_k): queries and keys are rotated by their positions, so a score
        depends on the offset between them."""
        n, s_q, d = query.shape
        s_k = key.shape[1]
        h, dh = self.n_heads, self.head_dim
        q = self.Wq(query).view(n, s_q, h, dh).transpose(1, 2)
        k = self.Wk(key).view(n, s_k, h, dh).transpose(1, 2)
        v = self.Wv(value).view(n, s_k, h, dh).transpose(1, 2)
        if rotary is not None:
            q, k = _rotate(q, *rotary), _rotate(k, *rotary)
        attn_mask = None if key_mask is None else key_mask[:, None, None, :]
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask,
                                             dropout_p=self.dropout if self.training else 0.0)
        return self.Wo(out.transpose(1, 2).reshape(n, s_q, d))
