"""Skeleto-temporal building blocks of the ST-VAE (docs/design.md §4; SALAD's skeleton conv / pool layers).

Everything works on ``[B, T, J, D]`` tensors (batch, frames, joints, channels):

* :class:`GraphConv` -- ``linear1(x_i) + mean_{j ∈ N(i) ∪ {i}} linear2(x_j)`` over the skeleton graph.
* :class:`STConv` -- graph conv plus a per-joint temporal ``Conv1d`` (kernel k, "same" padding), summed.
* :class:`ResSTConv` -- ``x + Dropout(STConv(act(norm(STConv(act(norm(x)))))))``.
* :class:`STPool` / :class:`STUnpool` -- fixed joint pooling 22 -> 12 -> 7 (overlapping groups, mean)
  with ×2 temporal average pooling, and the transposed joint map with ×2 linear upsampling.
* :class:`MultiLinear` -- one Linear per latent joint (the VAE's mean/logvar head).

Module and tensor names (``graph_conv.linear1``, ``adj_matrix``, ``temp_conv``, ``layers.<i>``,
``skeleton_pool``, ``skeleton_unpool``, ``weight [n, in, out]``) follow SALAD's published VAE state dict,
so its checkpoint loads strictly. The joint groups and coarse skeleton graphs below are SALAD's (facts
read from seokhyeonhong/salad ``models/skeleton/pool.py`` as vendored in style-salad forks).

Masks: ``mask [B, T]`` (True = real frame) zeroes padded frames right before every temporal
convolution and before temporal pooling, which is exactly what the convolution's own zero padding
would see on an unpadded clip. So a clip padded to any length encodes, on its real frames, to the same
latent as the clip alone (for lengths that are multiples of 4), whatever the padding holds.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from hyperlora_core.motion.skeleton import NUM_JOINTS, PARENTS

__all__ = [
    "SKELETON_EDGES", "POOL_GROUPS", "POOLED_EDGES", "GraphConv", "STConv", "ResSTConv", "STPool",
    "STUnpool", "MultiLinear", "adjacency", "activation", "masked",
]


def _edges_from_adjacency(adj_list: list[list[int]]) -> list[tuple[int, int]]:
    return [(i, j) for i, nbrs in enumerate(adj_list) for j in nbrs if i < j]


# The SMPL-22 kinematic tree (parent, child) -- SALAD's t2m adjacency list is exactly this tree.
SKELETON_EDGES: list[tuple[int, int]] = [(int(p), c) for c, p in enumerate(PARENTS) if p >= 0]

# Joint groups of the two pooling levels: output joint k averages the input joints in POOL_GROUPS[l][k].
POOL_GROUPS: tuple[tuple[tuple[int, ...], ...], ...] = (
    (  # 22 -> 12: root, L hip, L leg, R hip, R leg, spine, chest, L shoulder, L arm, R shoulder, R arm, head
        (0, 1, 2, 3), (0, 1, 4), (4, 7, 10), (0, 2, 5), (5, 8, 11), (0, 3, 6, 9), (9, 6, 12, 13, 14),
        (9, 13, 16), (16, 18, 20), (9, 14, 17), (17, 19, 21), (9, 12, 15),
    ),
    (  # 12 -> 7: root, L lower, R lower, spine, L upper, R upper, head
        (0, 1, 3, 5), (0, 1, 2), (0, 3, 4), (0, 5, 6), (6, 7, 8), (6, 9, 10), (6, 11),
    ),
)

# Skeleton graphs after each pooling level (12 and 7 joints).
POOLED_EDGES: tuple[list[tuple[int, int]], ...] = (
    _edges_from_adjacency([[1, 3, 5], [0, 2], [1], [0, 4], [3], [0, 6], [5, 7, 9, 11], [6, 8], [7], [6, 10],
                           [9], [6]]),
    _edges_from_adjacency([[1, 2, 3], [0], [0], [0, 4, 5, 6], [3], [3], [3]]),
)
LEVEL_JOINTS = (NUM_JOINTS, len(POOL_GROUPS[0]), len(POOL_GROUPS[1]))  # 22, 12, 7
LEVEL_EDGES = (SKELETON_EDGES, POOLED_EDGES[0], POOLED_EDGES[1])


def adjacency(edges: list[tuple[int, int]], num_joints: int) -> torch.Tensor:
    """Symmetric 0/1 adjacency with self loops (a joint is its own neighbour in the graph mean)."""
    a = torch.eye(num_joints)
    for i, j in edges:
        a[i, j] = a[j, i] = 1.0
    return a


def activation(name: str) -> nn.Module:
    return {"gelu": nn.GELU, "relu": nn.ReLU, "silu": nn.SiLU}[name]()


def masked(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Zero the padded frames of ``x [B, T, ...]``; ``where`` rather than a product, so that even NaN or
    inf padding cannot leak into real frames."""
    if mask is None:
        return x
    m = mask.reshape(mask.shape + (1,) * (x.dim() - 2))
    return torch.where(m, x, torch.zeros((), dtype=x.dtype, device=x.device))


class GraphConv(nn.Module):
    """Graph convolution: self term plus the degree-normalised neighbourhood mean (SALAD's GraphConv)."""

    def __init__(self, in_channels: int, out_channels: int, bias: bool = True):
        super().__init__()
        self.linear1 = nn.Linear(in_channels, out_channels, bias=bias)
        self.linear2 = nn.Linear(in_channels, out_channels, bias=bias)

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        # + 1e-6 as in the reference, so loaded checkpoints see the same arithmetic.
        neigh = torch.matmul(adj, self.linear2(x)) / (adj.sum(dim=-1, keepdim=True) + 1e-6)
        return self.linear1(x) + neigh


class STConv(nn.Module):
    """Skeleto-temporal convolution: graph conv (per frame) + temporal Conv1d (per joint), summed."""

    def __init__(self, edges: list[tuple[int, int]], num_joints: int, in_channels: int, out_channels: int,
                 kernel_size: int):
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"STConv kernel_size must be odd, got {kernel_size}")
        self.graph_conv = GraphConv(in_channels, out_channels)
        # A state-dict entry in SALAD (a frozen Parameter there); a buffer here, same key and values.
        self.register_buffer("adj_matrix", adjacency(edges, num_joints))
        self.temp_conv = nn.Conv1d(in_channels, out_channels, kernel_size, padding=(kernel_size - 1) // 2)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        b, t, j, d = x.shape
        graph_out = self.graph_conv(x, self.adj_matrix)
        temp_in = masked(x, mask).permute(0, 2, 3, 1).reshape(b * j, d, t)
        temp_out = self.temp_conv(temp_in).reshape(b, j, -1, t).permute(0, 3, 1, 2)
        return graph_out + temp_out


class ResSTConv(nn.Module):
    """Residual pair of STConvs; ``layers`` indices 2 and 5 are the convs (SALAD's Sequential layout)."""

    def __init__(self, edges: list[tuple[int, int]], num_joints: int, channels: int, kernel_size: int,
                 act: str, norm: str, dropout: float):
        super().__init__()

        def norm_layer() -> nn.Module:
            return nn.LayerNorm(channels) if norm == "layer" else nn.Identity()

        self.layers = nn.Sequential(
            norm_layer(), activation(act), STConv(edges, num_joints, channels, channels, kernel_size),
            norm_layer(), activation(act), STConv(edges, num_joints, channels, channels, kernel_size),
            nn.Dropout(dropout),
        )

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        h = x
        for layer in self.layers:
            h = layer(h, mask) if isinstance(layer, STConv) else layer(h)
        return x + h


class STPool(nn.Module):
    """Joint pooling by the fixed group means of ``POOL_GROUPS[depth]``, then ×2 temporal averaging."""

    def __init__(self, depth: int):
        super().__init__()
        groups = POOL_GROUPS[depth]
        w = torch.zeros(len(groups), LEVEL_JOINTS[depth])
        for k, members in enumerate(groups):
            w[k, list(members)] = 1.0
        self.register_buffer("skeleton_pool", w / w.sum(dim=1, keepdim=True))  # [J_out, J_in]

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        b, t, _, d = x.shape
        out = torch.matmul(self.skeleton_pool, masked(x, mask))
        t2 = t // 2  # AvgPool1d(2, 2) semantics: an odd last frame is dropped
        out = out[:, : 2 * t2].reshape(b, t2, 2, out.shape[2], d).mean(dim=2)
        new_mask = None if mask is None else mask[:, : 2 * t2].reshape(b, t2, 2).any(dim=2)
        return out, new_mask


class STUnpool(nn.Module):
    """Transposed joint map (each fine joint sums the coarse groups it belongs to) and ×2 linear
    temporal upsampling (``nn.Upsample(scale_factor=2, mode="linear")`` in the reference)."""

    def __init__(self, depth: int):
        super().__init__()
        groups = POOL_GROUPS[depth]
        w = torch.zeros(LEVEL_JOINTS[depth], len(groups))
        for k, members in enumerate(groups):
            w[list(members), k] = 1.0
        self.register_buffer("skeleton_unpool", w)  # [J_fine, J_coarse], deliberately not normalised

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _, d = x.shape
        out = torch.matmul(self.skeleton_unpool, x)
        j = out.shape[2]
        out = out.permute(0, 2, 3, 1).reshape(b * j, d, t)
        out = F.interpolate(out, scale_factor=2.0, mode="linear", align_corners=False)
        return out.reshape(b, j, d, 2 * t).permute(0, 3, 1, 2)


class MultiLinear(nn.Module):
    """``n`` independent Linears applied to the ``n`` slots of ``x [..., n, in]``; weight ``[n, in, out]``."""

    def __init__(self, in_features: int, out_features: int, n: int, bias: bool = True):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, out_features)) if bias else None
        # nn.Linear's default init, per slot.
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.einsum("...ni,nio->...no", x, self.weight)
        return out if self.bias is None else out + self.bias
