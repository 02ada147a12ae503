"""The SALAD denoiser with externally drivable FiLM (docs/design.md §4; docs/model_interfaces.md).

Forward (v-prediction on the VAE latent): ``input_process`` (D -> W per latent token) -> sinusoidal
positional embedding over the flattened (frame, joint) tokens -> skip transformer of STTransformer
layers cross-attending to ``word_emb(text)`` (E -> W) -> ``output_process`` (W -> D).

The timestep enters only through the F = 4·n_layers FiLM generators, each ``Linear(W -> 2W)`` of
φ = SiLU(e_t). :meth:`Denoiser.base_film` gives every generator's output ``[B, F, 2W]`` for timesteps t;
``forward(..., film=table)`` uses row b of an externally computed table instead -- how stylized rows
(HyperLoRA: ``(W + B(s)A(s)) φ(e_t) + b``, docs/design.md §4) and precomputed per-step tables (docs/design.md §4,
"Why precompute pays") are fed. Rows of one batch may therefore carry different styles.

Positions: SALAD encodes frame and joint together with one sinusoid over the flattened token index
t·J + j (no separate time encoding, no learned joint embedding -- such a table would be a key the real
checkpoint lacks, so strict loading rules it out); for real frames that index does not depend on padding.

Key names equal SALAD's published denoiser state dict (``input_process.layers.*``,
``timestep_emb.*``, ``word_emb.*``, ``transformer.{input_blocks,middle_block,output_blocks,skip_blocks}.*``,
``output_process.layers.*``) with the frozen CLIP model's keys left out; see ``layers.py`` for which
names are verified.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import DenoiserConfig
from .layers import InputProcess, OutputProcess, PositionalEmbedding, SkipTransformer, TimestepEmbedding, film_names
from .skeleton_conv import masked

__all__ = ["Denoiser"]


class Denoiser(nn.Module):
    """``forward(z [B,T',7,D], t [B], text [B,L,E], text_mask [B,L], latent_mask [B,T'], film=None)
    -> v [B,T',7,D]`` (masks: True = real)."""

    def __init__(self, cfg: DenoiserConfig):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.input_process = InputProcess(cfg.latent_dim, w)
        self.output_process = OutputProcess(w, cfg.latent_dim)
        self.timestep_emb = TimestepEmbedding(w)
        self.word_emb = nn.Linear(cfg.text_dim, w)
        self.pos_emb = PositionalEmbedding(w, cfg.dropout)
        self.transformer = SkipTransformer(cfg)
        self._films = [film for layer in self.transformer.layers() for film in layer.films()]

    # ---- FiLM tables -------------------------------------------------------------------------------

    @property
    def num_films(self) -> int:
        return len(self._films)

    @property
    def width(self) -> int:
        return self.cfg.width

    def film_names(self) -> list[str]:
        """Module paths of the generators in table order (``transformer.input_blocks.0.temp_film``, ...)."""
        return film_names(self.cfg.n_layers)

    def film_linears(self) -> list[nn.Linear]:
        """The F frozen ``Linear(W -> 2W)`` of the generators, in table order."""
        return [f.proj for f in self._films]

    def film_weight(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Stacked generator weights ``[F, 2W, W]`` and biases ``[F, 2W]`` (differentiable views)."""
        lins = self.film_linears()
        return torch.stack([l.weight for l in lins]), torch.stack([l.bias for l in lins])

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """e_t ``[B, W]`` for integer timesteps ``t [B]``."""
        t = torch.as_tensor(t, device=self.word_emb.weight.device)
        return self.timestep_emb(t.reshape(-1))

    @staticmethod
    def film_inputs(e_t: torch.Tensor) -> torch.Tensor:
        """φ = SiLU(e_t): what every FiLM Linear sees."""
        return F.silu(e_t)

    def film_from_phi(self, phi: torch.Tensor) -> torch.Tensor:
        """``W φ + b`` for every generator: ``phi [B, W] -> [B, F, 2W]``."""
        weight, bias = self.film_weight()
        return torch.einsum("fow,bw->bfo", weight, phi) + bias

    def base_film(self, t: torch.Tensor) -> torch.Tensor:
        """Unstylized FiLM outputs ``[B, F, 2W]`` for timesteps ``t [B]``."""
        return self.film_from_phi(self.film_inputs(self.time_embedding(t)))

    # ---- forward -----------------------------------------------------------------------------------

    def forward(self, z: torch.Tensor, t: torch.Tensor | None, text: torch.Tensor, text_mask: torch.Tensor,
                latent_mask: torch.Tensor | None = None, film: torch.Tensor | None = None) -> torch.Tensor:
        b, tl, j, d = z.shape
        if j != self.cfg.num_joints or d != self.cfg.latent_dim:
            raise ValueError(f"Denoiser: expected z [B, T', {self.cfg.num_joints}, {self.cfg.latent_dim}], "
                             f"got {tuple(z.shape)}")
        if text.shape[0] != b or text.shape[-1] != self.cfg.text_dim or text_mask.shape != text.shape[:2]:
            raise ValueError(f"Denoiser: expected text [{b}, L, {self.cfg.text_dim}] and text_mask [{b}, L], "
                             f"got {tuple(text.shape)} and {tuple(text_mask.shape)}")
        films = self._film_table(b, t, film)
        text_mask = text_mask.to(torch.bool)
        if latent_mask is not None:
            if latent_mask.shape != (b, tl):
                raise ValueError(f"Denoiser: expected latent_mask [{b}, {tl}], got {tuple(latent_mask.shape)}")
            latent_mask = latent_mask.to(torch.bool)
            z = masked(z, latent_mask)  # padding content (even NaN) can never reach a real frame

        x = self.input_process(z)
        x = self.pos_emb(x.reshape(b, tl * j, -1)).reshape(b, tl, j, -1)
        memory = self.word_emb(masked(text, text_mask))
        # temporal attention runs over rows (b, j) in b-major order, as x.transpose(1, 2).reshape(B*J, ...)
        temp_mask = None if latent_mask is None else latent_mask.repeat_interleave(j, dim=0)
        x = self.transformer(x, memory, films, temp_mask, text_mask)
        return self.output_process(x)

    def _film_table(self, b: int, t: torch.Tensor | None, film: torch.Tensor | None) -> torch.Tensor:
        if film is None:
            if t is None:
                raise ValueError("Denoiser: give timesteps t or a film table")
            films = self.base_film(t)
            if films.shape[0] == 1 and b > 1:  # one timestep for the whole batch
                films = films.expand(b, -1, -1)
        else:
            films = film
        want = (b, self.num_films, 2 * self.cfg.width)
        if tuple(films.shape) != want:
            raise ValueError(f"Denoiser: expected film [{', '.join(map(str, want))}], got {tuple(films.shape)}; "
                             f"t must be [B] or [1]")
        return films
