"""Style encoder f_θ (docs/design.md §4; the paper's Sec. 4.1, Eq. 7: s = f_θ(z_0^ref); style-salad's
``StyleMLP`` in ``src/style_salad/models/style.py``).

A per-token MLP on the VAE latent (``mlp``: Linear D->H, ReLU, ..., Linear H->S; reference 32->256x4),
a masked mean over real latent frames and all 7 joints, then L2 normalisation: s = f_θ(z) ∈ S^{S-1}.

The reference's ``StyleMLP`` divides the token sum by the number of real *frames* (not frames × joints) and
returns it unnormalised; its caller (``t2sm.py``, ``_extract_style_embedding``) L2-normalises, which cancels
that constant, so our true mean followed by the normalisation gives the same s. The attribute is
``mlp`` so adapter keys ``style_encoder.mlp.<i>.weight`` load as they are. Callers should encode a
style reference with the VAE *mean* (docs/design.md §4): the same reference then always gives the same s.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import StyleEncoderConfig

__all__ = ["StyleEncoder"]


class StyleEncoder(nn.Module):
    """``forward(z [B,T',7,D], latent_mask [B,T'] | None) -> s [B,S]``, unit L2 norm."""

    def __init__(self, cfg: StyleEncoderConfig):
        super().__init__()
        self.cfg = cfg
        dims = [cfg.latent_dim] + [cfg.hidden_dim] * (cfg.num_layers - 1) + [cfg.style_dim]
        layers: list[nn.Module] = []
        for i in range(cfg.num_layers):
            if i:
                layers.append(nn.ReLU())
            layers.append(nn.Linear(dims[i], dims[i + 1]))
        self.mlp = nn.Sequential(*layers)

    @property
    def style_dim(self) -> int:
        return self.cfg.style_dim

    def pooled(self, z: torch.Tensor, latent_mask: torch.Tensor | None = None) -> torch.Tensor:
        """The masked token mean before normalisation ``[B, S]``."""
        if z.dim() != 4 or z.shape[-1] != self.cfg.latent_dim:
            raise ValueError(f"StyleEncoder: expected z [B, T', J, {self.cfg.latent_dim}], got {tuple(z.shape)}")
        h = self.mlp(z)  # [B, T', J, S]
        if latent_mask is None:
            return h.mean(dim=(1, 2))
        if latent_mask.shape != z.shape[:2]:
            raise ValueError(f"StyleEncoder: expected latent_mask {tuple(z.shape[:2])}, got {tuple(latent_mask.shape)}")
        m = latent_mask.to(torch.bool)[:, :, None, None]
        h = torch.where(m, h, torch.zeros((), dtype=h.dtype, device=h.device))
        count = (m.sum(dim=(1, 2)) * z.shape[2]).clamp(min=1).to(h.dtype)  # real tokens
        return h.sum(dim=(1, 2)) / count

    def forward(self, z: torch.Tensor, latent_mask: torch.Tensor | None = None) -> torch.Tensor:
        return F.normalize(self.pooled(z, latent_mask), dim=-1)
