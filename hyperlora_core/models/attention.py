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

__all__ = ["MultiheadAttention"]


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
                key_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``query [N, S_q, D]``, ``key``/``value [N, S_k, D]``, ``key_mask [N, S_k]`` bool
        (True = the key takes part; None = all do) -> ``[N, S_q, D]``."""
        n, s_q, d = query.shape
        s_k = key.shape[1]
        h, dh = self.n_heads, self.head_dim
        q = self.Wq(query).view(n, s_q, h, dh).transpose(1, 2)
        k = self.Wk(key).view(n, s_k, h, dh).transpose(1, 2)
        v = self.Wv(value).view(n, s_k, h, dh).transpose(1, 2)
        attn_mask = None if key_mask is None else key_mask[:, None, None, :]
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask,
                                             dropout_p=self.dropout if self.training else 0.0)
        return self.Wo(out.transpose(1, 2).reshape(n, s_q, d))
