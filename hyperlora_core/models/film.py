"""FiLM generators of the denoiser (docs/design.md §4; SALAD's ``DenseFiLM``).

Each generator is ``SiLU -> Linear(W, 2W)`` of the timestep embedding e_t alone; its output chunks into
(scale, shift), applied to a sub-block's output as ``out * (scale + 1) + shift`` before the residual add.
Because the input is φ(e_t) = SiLU(e_t), a FiLM vector depends on the timestep only -- the fact the
HyperLoRA precompute exploits (``film(s, t) = (W + ΔW(s)) φ(e_t) + b``, docs/design.md §4).

``linear`` is an ``nn.Sequential`` so the reference key ``<x>_film.linear.1.weight`` is ours too.
"""
from __future__ import annotations

import torch
import torch.nn as nn

__all__ = ["DenseFiLM", "featurewise_affine", "split_film"]


class DenseFiLM(nn.Module):
    """``SiLU -> Linear(width, 2 * width)``; ``forward(e_t [B, W]) -> [B, 2W]`` (scale then shift)."""

    def __init__(self, width: int):
        super().__init__()
        self.linear = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))

    @property
    def proj(self) -> nn.Linear:
        """The Linear W -> 2W (the frozen (W, b) HyperLoRA adapts)."""
        return self.linear[1]

    def forward(self, e_t: torch.Tensor) -> torch.Tensor:
        return self.linear(e_t)


def split_film(film: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A FiLM vector ``[B, 2W]`` -> (scale, shift), each ``[B, 1, 1, W]`` to broadcast over [B, T, J, W]."""
    scale, shift = film[:, None, None, :].chunk(2, dim=-1)
    return scale, shift


def featurewise_affine(x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
    """``x * (scale + 1) + shift`` with (scale, shift) from ``film [B, 2W]``."""
    scale, shift = split_film(film)
    return x * (scale + 1) + shift
