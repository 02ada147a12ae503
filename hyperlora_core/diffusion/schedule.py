"""The DDIM noise schedule with v-prediction (docs/design.md §4 "Diffusion"). No network lives here.

Notation: ᾱ_t = alphas_cumprod[t], α_t = sqrt(ᾱ_t), σ_t = sqrt(1 − ᾱ_t), so α_t² + σ_t² = 1 and

    z_t  = α_t x0 + σ_t ε                     (``add_noise``)
    v    = α_t ε − σ_t x0                     (``v_target``)
    x0   = α_t z_t − σ_t v                    (``predict_x0``)
    ε    = σ_t z_t + α_t v                    (``predict_eps``)

A deterministic DDIM move (η = 0) between two noise levels a → b keeps the predicted (x0, ε) and
re-mixes them at level b: z_b = α_b x0̂ + σ_b ε̂. ``step`` is that move downwards (t → t_prev),
``inversion_step`` the same move upwards (t_prev → t). Both are exact whenever the prediction is
exact (the oracle tests in ``tests/diffusion/test_schedule.py`` prove this).

Conventions (chosen, and fixed here so every caller agrees):

* **Timesteps** use diffusers' "leading" spacing with an offset: for n steps over N train steps,
  ratio = N // n and the timesteps are ``(arange(n) * ratio)[::-1] + offset``. The default offset is
  0, the reference's (it builds diffusers' ``DDIMScheduler`` with library defaults): with N = 1000 and
  n = 50 the timesteps are 980, 960, …, 0; offset 1 gives 981, …, 1. Leading spacing never visits the
  noisiest train step (999) but keeps every step the same size. An offset that would push the first
  timestep past N − 1 (e.g. n = N with offset 1) is rejected.
* **Zero terminal SNR** (optional, ``zero_terminal_snr=True``): the betas are rescaled so that
  √ᾱ keeps its first value and reaches exactly 0 at t = N − 1 (Lin et al. 2024, Alg. 1). v-prediction
  stays well defined there (v = −x0).
* **What the network predicts** (``prediction_type``): "v_prediction" (SALAD's, the default) or "sample"
  (the network outputs x0̂ itself, as MDM's denoiser does). Every caller turns the network's raw output
  into v with :meth:`DDIMSchedule.output_to_v` and trains it against :meth:`DDIMSchedule.training_target`,
  so the sampler, guidance and inversion do all their algebra in v whatever the network predicts. For a
  fixed z_t the map x0̂ -> v is affine, so classifier-free guidance mixes the same way in either.
* **Final alpha = 1**: the level below the last timestep is the clean sample (ᾱ = 1, σ = 0; the
  diffusers ``set_alpha_to_one=True`` convention), so the last DDIM step returns x0̂ itself. Any
  t < 0 means that clean level. At the clean level v = ε, so ``inversion_step`` from t_prev < 0
  reads the model output as ε and keeps the clean latent as x0. A network must still be given an
  integer label for the clean level: ``model_timestep`` maps it to 0 (ᾱ_0 = 0.99915, the nearest
  trained level).
"""
from __future__ import annotations

import torch

TensorOrInt = "torch.Tensor | int"
# The same two names as models.config.PREDICTION_TYPES (diffusion may not import models: sibling layers).
PREDICTION_TYPES = ("v_prediction", "sample")


class DDIMSchedule:
    """Scaled-linear betas, ``alphas_cumprod`` and the v-prediction DDIM algebra.

    Coefficients are kept in float64 on the CPU and cast to the sample's dtype and device when used,
    so the schedule is device-agnostic and the same object serves every batch.
    """

    def __init__(self, num_train_steps: int = 1000, beta_start: float = 0.00085, beta_end: float = 0.012,
                 steps_offset: int = 0, zero_terminal_snr: bool = False, prediction_type: str = "v_prediction"):
        if num_train_steps < 2:
            raise ValueError(f"DDIMSchedule: expected num_train_steps >= 2, found {num_train_steps}")
        if not 0.0 < beta_start <= beta_end < 1.0:
            raise ValueError(f"DDIMSchedule: expected 0 < beta_start <= beta_end < 1, found {beta_start}, {beta_end}")
        if prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"DDIMSchedule: prediction_type must be one of {PREDICTION_TYPES}, found {prediction_type!r}")
        self.prediction_type = prediction_type
        self.num_train_steps = int(num_train_steps)
        self.beta_start = float(beta_start)
        self.beta_end = float(beta_end)
        self.steps_offset = int(steps_offset)
        self.zero_terminal_snr = bool(zero_terminal_snr)
        root = torch.linspace(self.beta_start ** 0.5, self.beta_end ** 0.5, self.num_train_steps, dtype=torch.float64)
        self.betas = root * root
        self.alphas_cumprod = torch.cumprod(1.0 - self.betas, dim=0)
        if self.zero_terminal_snr:
            self.alphas_cumprod = self._rescaled_zero_snr(self.alphas_cumprod)
            prev = torch.cat([torch.ones(1, dtype=torch.float64), self.alphas_cumprod[:-1]])
            self.betas = 1.0 - self.alphas_cumprod / prev

    @classmethod
    def from_config(cls, cfg, steps_offset: int = 0) -> "DDIMSchedule":
        """The schedule a model was trained on (``models.config.DiffusionConfig``), with the sampler's offset."""
        return cls(cfg.num_train_steps, cfg.beta_start, cfg.beta_end, steps_offset=steps_offset,
                   zero_terminal_snr=cfg.zero_terminal_snr, prediction_type=cfg.prediction_type)

    @staticmethod
    def _rescaled_zero_snr(alphas_cumprod: torch.Tensor) -> torch.Tensor:
        """Shift and scale √ᾱ so its first value is kept and its last is 0 (Lin et al. 2024, Alg. 1)."""
        a = alphas_cumprod.sqrt()
        first, last = a[0].clone(), a[-1].clone()
        a = (a - last) * first / (first - last)
        return a * a

    # ------------------------------------------------------------------ timesteps
    def timesteps(self, n: int) -> torch.Tensor:
        """Descending LongTensor[n] of sampler timesteps (leading spacing + offset, see module doc)."""
        if n < 1 or n > self.num_train_steps:
            raise ValueError(f"DDIMSchedule.timesteps: expected 1 <= n <= {self.num_train_steps}, found {n}")
        ratio = self.num_train_steps // n
        ts = torch.arange(n, dtype=torch.long).flip(0) * ratio + self.steps_offset
        if int(ts[0]) >= self.num_train_steps:
            raise ValueError(f"DDIMSchedule.timesteps: offset {self.steps_offset} pushes the first timestep "
                             f"past {self.num_train_steps - 1} for n={n}")
        return ts

    def prev_timesteps(self, n: int) -> torch.Tensor:
        """The level each step of ``timesteps(n)`` moves to: t − ratio (negative = the clean level)."""
        return self.timesteps(n) - self.num_train_steps // n

    def step_pairs(self, n: int) -> list[tuple[int, int]]:
        """[(t, t_prev), …] in reverse-process order."""
        return list(zip(self.timesteps(n).tolist(), self.prev_timesteps(n).tolist()))

    def inversion_pairs(self, n: int) -> list[tuple[int, int]]:
        """[(t_prev, t), …] in inversion order: the reverse process's moves, undone last-first."""
        return [(tp, t) for (t, tp) in reversed(self.step_pairs(n))]

    @staticmethod
    def model_timestep(t: int) -> int:
        """The integer label a network is given for level ``t`` (the clean level t < 0 maps to 0)."""
        return max(int(t), 0)

    # ------------------------------------------------------------------ coefficients
    def alpha_bar(self, t: TensorOrInt) -> torch.Tensor:
        """ᾱ at ``t`` (int or LongTensor); 1 for t < 0 (the clean level). float64, CPU."""
        tt = torch.as_tensor(t, dtype=torch.long).cpu()
        if bool((tt >= self.num_train_steps).any()):
            raise ValueError(f"DDIMSchedule: timestep out of range: {tt.tolist()} (max {self.num_train_steps - 1})")
        clean = tt < 0
        out = self.alphas_cumprod[tt.clamp(min=0)]
        return torch.where(clean, torch.ones_like(out), out)

    def _coeffs(self, t: TensorOrInt, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(α_t, σ_t) broadcastable against ``like`` ([B, ...]): scalar t, or one t per row."""
        ab = self.alpha_bar(t)
        alpha = ab.sqrt()
        sigma = (1.0 - ab).clamp(min=0.0).sqrt()
        if alpha.ndim == 1:
            if alpha.shape[0] != like.shape[0]:
                raise ValueError(f"DDIMSchedule: {alpha.shape[0]} timesteps for a batch of {like.shape[0]}")
            shape = (-1,) + (1,) * (like.ndim - 1)
            alpha, sigma = alpha.view(shape), sigma.view(shape)
        elif alpha.ndim != 0:
            raise ValueError(f"DDIMSchedule: timesteps must be a scalar or 1-D, found shape {tuple(alpha.shape)}")
        return (alpha.to(device=like.device, dtype=like.dtype), sigma.to(device=like.device, dtype=like.dtype))

    # ------------------------------------------------------------------ identities
    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        a, s = self._coeffs(t, x0)
        return a * x0 + s * noise

    def v_target(self, x0: torch.Tensor, noise: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        a, s = self._coeffs(t, x0)
        return a * noise - s * x0

    def predict_x0(self, z_t: torch.Tensor, v: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        a, s = self._coeffs(t, z_t)
        return a * z_t - s * v

    def predict_eps(self, z_t: torch.Tensor, v: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        a, s = self._coeffs(t, z_t)
        return s * z_t + a * v

    # ------------------------------------------------------------------ the network's parameterisation
    def output_to_v(self, z_t: torch.Tensor, output: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        """The network's raw output at ``(z_t, t)`` as v: itself under "v_prediction"; from x0̂ under
        "sample", v = (α_t z_t − x0̂) / σ_t (``t`` is a network label, so σ_t > 0)."""
        if self.prediction_type == "v_prediction":
            return output
        a, s = self._coeffs(t, z_t)
        return (a * z_t - output) / s

    def training_target(self, x0: torch.Tensor, noise: torch.Tensor, t: TensorOrInt) -> torch.Tensor:
        """What the network is trained to output for ``z_t = add_noise(x0, noise, t)``: v, or x0 itself."""
        return self.v_target(x0, noise, t) if self.prediction_type == "v_prediction" else x0

    # ------------------------------------------------------------------ DDIM moves
    def move(self, z: torch.Tensor, v: torch.Tensor, t_from: TensorOrInt, t_to: TensorOrInt) -> torch.Tensor:
        """Deterministic DDIM move of ``z`` from level ``t_from`` to ``t_to`` with the prediction ``v``
        made at ``t_from``: keep (x0̂, ε̂), re-noise to ``t_to``."""
        a, s = self._coeffs(t_from, z)
        a_to, s_to = self._coeffs(t_to, z)
        x0 = a * z - s * v
        eps = s * z + a * v
        return a_to * x0 + s_to * eps

    def step(self, z_t: torch.Tensor, v: torch.Tensor, t: TensorOrInt, t_prev: TensorOrInt) -> torch.Tensor:
        """One reverse DDIM step (η = 0): z_t → z_{t_prev}; t_prev < 0 returns x0̂."""
        return self.move(z_t, v, t, t_prev)

    def inversion_step(self, z_prev: torch.Tensor, v: torch.Tensor, t_prev: TensorOrInt,
                       t: TensorOrInt) -> torch.Tensor:
        """One DDIM inversion step z_{t_prev} → z_t, ``v`` predicted at (z_{t_prev}, ``model_timestep(t_prev)``).

        From the clean level (t_prev < 0) x0̂ is the latent itself and the model output is read as ε.
        """
        return self.move(z_prev, v, t_prev, t)
