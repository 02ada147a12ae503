"""HyperLoRA f_ψ: style embedding -> low-rank updates of every FiLM generator (docs/design.md §4; the
paper's Sec. 4.1 "Style Adapter", Eqs. 11-12: (A(s), B(s)) = split(f_ψ(s)), (γ, β) = split((W + B(s)A(s)) φ(e_t) + b)).

One hypernetwork per FiLM generator f (``nets[f]``, generator order = ``Denoiser.film_names()``):

    x    = project(s)                                  Linear(S, H), GELU, Linear(H, S)
    A(s) = head_A(x).view(r, W)                        LayerNorm(S), Linear(S, S), GELU, Linear(S, r·W)
    B(s) = head_B(x).view(2W, r)                       LayerNorm(S), Linear(S, S), GELU, Linear(S, 2W·r)
    film_f(s, t) = (W_f + scale · B(s) A(s)) φ(e_t) + b_f

``head_B``'s last Linear starts at zero, so ΔW = 0 and the adapted denoiser equals the frozen one until
training moves it. Layer structure, GELU, LayerNorm, the index of the last Linear (``head_A.3``) and the
init are style-salad's ``HyperLoRA`` (``src/style_salad/models/lora.py``: kaiming-uniform A head, zero B
head; ``configs/ours.yaml``: rank 2, scale 1, style 256, hidden 512);
the reference nests each net as ``denoiser.transformer.<layer>.<x>_film.lora`` -- checkpoint.py maps
those keys onto ``nets.<f>``.

Because φ depends on the timestep only, a stylized FiLM vector is a function of (style, step): the
merged weights W' = W + BA (:meth:`HyperLoRA.merged_weights`) or the per-step tables
(:meth:`HyperLoRA.film_table`) can be computed once per reference (docs/design.md §4, "Why precompute pays").
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from .config import HyperLoRAConfig

__all__ = ["HyperLoRA", "HyperLoRANet"]


class HyperLoRANet(nn.Module):
    """The hypernetwork of one FiLM generator ``Linear(film_in -> film_out)``: s -> (A [r, in], B [out, r])."""

    def __init__(self, cfg: HyperLoRAConfig, film_in: int, film_out: int):
        super().__init__()
        s, h, r = cfg.style_dim, cfg.hidden_dim, cfg.rank
        self.rank, self.film_in, self.film_out = r, film_in, film_out
        self.project = nn.Sequential(nn.Linear(s, h), nn.GELU(), nn.Linear(h, s))
        self.head_A = nn.Sequential(nn.LayerNorm(s), nn.Linear(s, s), nn.GELU(), nn.Linear(s, r * film_in))
        self.head_B = nn.Sequential(nn.LayerNorm(s), nn.Linear(s, s), nn.GELU(), nn.Linear(s, film_out * r))
        nn.init.kaiming_uniform_(self.head_A[-1].weight, a=math.sqrt(5))
        nn.init.zeros_(self.head_A[-1].bias)
        nn.init.zeros_(self.head_B[-1].weight)  # B(s) = 0: the adapter starts as the identity
        nn.init.zeros_(self.head_B[-1].bias)

    def forward(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.project(s)
        a = self.head_A(x).view(s.shape[0], self.rank, self.film_in)
        b = self.head_B(x).view(s.shape[0], self.film_out, self.rank)
        return a, b


class HyperLoRA(nn.Module):
    """All F hypernetworks; see the module docstring. ``s`` is ``[N, S]`` (one row per style)."""

    def __init__(self, cfg: HyperLoRAConfig, num_films: int, film_in: int, film_out: int | None = None):
        super().__init__()
        self.cfg = cfg
        self.num_films = int(num_films)
        self.film_in = int(film_in)
        self.film_out = int(film_out if film_out is not None else 2 * film_in)
        self.nets = nn.ModuleList([HyperLoRANet(cfg, self.film_in, self.film_out) for _ in range(self.num_films)])

    @property
    def scale(self) -> float:
        return float(self.cfg.scale)

    def _check(self, s: torch.Tensor) -> None:
        if s.dim() != 2 or s.shape[1] != self.cfg.style_dim:
            raise ValueError(f"HyperLoRA: expected s [N, {self.cfg.style_dim}], got {tuple(s.shape)}")

    def _check_denoiser(self, denoiser) -> None:
        if denoiser.num_films != self.num_films or denoiser.width != self.film_in:
            raise ValueError(f"HyperLoRA built for {self.num_films} generators of width {self.film_in}, "
                             f"denoiser has {denoiser.num_films} of width {denoiser.width}")

    def factors(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``A [N, F, r, W]`` and ``B [N, F, 2W, r]``."""
        self._check(s)
        pairs = [net(s) for net in self.nets]
        return torch.stack([a for a, _ in pairs], dim=1), torch.stack([b for _, b in pairs], dim=1)

    def delta(self, s: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """``scale · B(s) A(s) φ`` for every generator: ``s [N, S]``, ``phi [N, W]`` -> ``[N, F, 2W]``.
        Computed low-rank (A φ first), never forming the 2W×W update."""
        return self.factor_delta(*self.factors(s), phi)

    def factor_delta(self, a: torch.Tensor, b: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """``scale · B A φ`` for given factors ``A [N, F, r, W]``, ``B [N, F, 2W, r]`` (N may be 1 for ``phi [M, W]``:
        the same factors at every row) -> ``[max(N, M), F, 2W]``; :meth:`delta` with f_ψ's own factors."""
        n = max(a.shape[0], phi.shape[0])
        a, b, phi = a.expand(n, -1, -1, -1), b.expand(n, -1, -1, -1), phi.expand(n, -1)
        return self.scale * torch.einsum("nfor,nfr->nfo", b, torch.einsum("nfrw,nw->nfr", a, phi))

    def stylized_film(self, s: torch.Tensor, t: torch.Tensor, denoiser) -> torch.Tensor:
        """The stylized FiLM table for per-row timesteps, ``base_film(t) + delta(s, φ(e_t))`` ``[N, F, 2W]``
        (the training path: gradients reach ψ through the low-rank factors)."""
        self._check_denoiser(denoiser)
        phi = denoiser.film_inputs(denoiser.time_embedding(t))  # [N or 1, W]: einsum broadcasts one timestep
        return denoiser.film_from_phi(phi) + self.delta(s, phi)

    def merged_weights(self, s: torch.Tensor, denoiser) -> torch.Tensor:
        """W' = W + scale · B(s) A(s) for every generator: ``[N, F, 2W, W]``."""
        self._check_denoiser(denoiser)
        a, b = self.factors(s)
        weight, _ = denoiser.film_weight()
        return weight + self.scale * torch.einsum("nfor,nfrw->nfow", b, a)

    def film_table(self, s: torch.Tensor, denoiser, timesteps: torch.Tensor) -> torch.Tensor:
        """Stylized FiLM outputs for each sampler step: ``[N, K, F, 2W]`` for ``timesteps [K]``.
        Row ``[n, k]`` is what ``Denoiser.forward(..., film=...)`` takes at step k for style n."""
        return self.factor_table(*self.factors(s), denoiser, timesteps)

    def factor_table(self, a: torch.Tensor, b: torch.Tensor, denoiser, timesteps: torch.Tensor) -> torch.Tensor:
        """:meth:`film_table` for given factors ``A [N, F, r, W]``, ``B [N, F, 2W, r]`` -> ``[N, K, F, 2W]``."""
        self._check_denoiser(denoiser)
        phi = denoiser.film_inputs(denoiser.time_embedding(timesteps))  # [K, W]
        base = denoiser.film_from_phi(phi)  # [K, F, 2W]
        low = torch.einsum("nfrw,kw->nkfr", a, phi)
        return base[None] + self.scale * torch.einsum("nfor,nkfr->nkfo", b, low)
