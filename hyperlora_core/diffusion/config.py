"""Sampler settings: one frozen dataclass, the single source of defaults for every reverse process.

The numbers are the paper's (docs/design.md §4 "Sampling"): 50 DDIM steps, text CFG weight 7.5, style
CFG weight 1.5, style-encoder guidance on with step size λ = 0.75 over the whole reverse process.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..typed_config import TypedConfig

_INVERSION_CONDITIONS = ("uncond", "text")
_GUIDANCE_RULES = ("paper", "reference")
_INVERSION_STARTS = ("reference", "clean")
_GUIDANCE_SPACES = ("latent", "motion")
_FIT_PROMPTS = ("caption", "empty")
_STYLE_CFGS = ("paper", "stylized")


@dataclass(frozen=True)
class SamplerConfig(TypedConfig):
    """How one reverse (or inversion) process runs.

    steps            number of DDIM steps (the FiLM tables are precomputed for exactly these steps)
    w_text           text classifier-free-guidance weight: v_u + w_text (v_t − v_u)
    w_style          style CFG weight: … + w_style (v_ts − v_t)
    style_guidance   whether style-encoder guidance (gradient of ‖f_θ(ẑ0) − s‖² on z_t) runs
    guidance_lambda  the step size λ of the normalised style-guidance step z_t ← z_t − λ g/(‖g‖+eps)
    guidance_start,
    guidance_end     the window, as fractions of the reverse process, where style and constraint
                     guidance are on: step k of K (k = 0 is the noisiest) is guided iff
                     start ≤ k/K < end. (0, 1) means every step. Foot-contact guidance is not
                     windowed: it runs at every step.
    text_guidance_start  the fraction of the reverse process (as ``guidance_start``) before which text CFG is
                     off (w_text taken as 1, the style term kept): step k of K uses ``w_text`` iff
                     k/K ≥ text_guidance_start. 0 (the default, the paper's) guides every step. Guidance
                     limited to an interval (Kynkäänniemi et al. 2024) leaves the noisiest steps, where a
                     clip's posture is decided, to the text- and style-conditioned prediction.
    eps              the ε in the normalised step
    constraint_lambda  step size of the normalised constraint-guidance step (same scheme, own weight)
    root_weight      weight of the root-trajectory loss inside the constraint loss
    keyframe_weight  weight of the keyframe loss inside the constraint loss
    foot_lambda      step size of the normalised foot-contact guidance step on every row and at every
                     step (planted toes held still, constraints.foot_contact_loss); 0 (the default) turns
                     it off
    steps_offset     added to the "leading" timestep spacing (diffusers ``steps_offset``): 0, the
                     reference's, gives 980, 960, …, 0 for 50 steps over 1000 train steps
    inversion_condition  "uncond" (the paper's transfer: invert with the unconditional prediction) or
                     "text" (invert with the text-conditioned prediction of the source caption)
    guidance_rule    "paper": L = ‖f_θ(ẑ0) − s‖² on the unit embedding (the paper's Eq. for L_style) and the
                     step λ g/(‖g‖+ε); "reference": style-salad's ``sampling_guidance`` ("combined" mode):
                     L = mean((StyleMLP(ẑ0) − s)²) with the *unnormalised* StyleMLP output (token sum over
                     real frames) and the step g/max(‖g‖, 1e-6), whose length is 1 whatever λ is
                     (docs/design.md "Where we differ from the reference")
    guidance_space   "latent" (the paper's): the style-guidance loss reads f_θ(ẑ0); "motion": it reads
                     f_θ(E(D(ẑ0))), ẑ0 decoded to motion and encoded back by the VAE, so the gradient reaches
                     z_t through the decoded motion (docs/fidelity.md, "Style guidance through the decoded
                     motion"). Needs the sampler's constraint guide (the VAE); "latent" does not
    inversion_start  "reference": the clean source latent is taken as the sample at t = 0 and inverted
                     by K − 1 moves 0 → t_{K-1} → … → t_1 (style-salad's ``_invert_source_motion``);
                     "clean": one extra move first, from the clean level (ᾱ = 1) to t = 0, so the
                     inversion undoes exactly the sampler's last step
    reference_fit_steps  0 (the default, the paper's): a reference's FiLM factors are f_ψ(f_θ(reference)). N > 0:
                     they start there and are fitted to the reference itself by N Adam steps at learning rate
                     ``reference_fit_lr``, ``reference_fit_batch`` (t, noise) draws a step from a generator
                     seeded by ``reference_fit_seed`` (diffusion/reference_fit.py; an opt-in mode, not the
                     paper's method)
    reference_fit_prompt  what the fit conditions the denoiser on: "empty" (the empty prompt: the factors explain
                     the whole clip) or "caption" (the reference's own caption where its source has one, as the
                     adapter was trained, so the text explains the content and the factors the rest; the empty
                     prompt for a reference without one)
    reference_fit_prior  μ ≥ 0 of the fit's pull towards f_ψ's factors (A₀, B₀): the fit minimises
                     L + μ (‖A − A₀‖² + ‖B − B₀‖²) / (‖A₀‖² + ‖B₀‖²), so what the one clip does not pin down stays
                     what f_ψ learned from every clip of the training styles (0, the default: no pull)
    reference_fit_until  the fraction of the reverse process, from its noisiest step, whose FiLM tables are the
                     fitted ones (1, the default: every step); the steps after it keep f_ψ's tables, so a fit can set
                     the posture (decided at high noise) and leave the details f_ψ learned from every clip of a
                     style to f_ψ. The fit itself is the same for every value
    reference_fit_noisiest  the fraction of the sampler's timesteps, from the noisiest, that the fit draws its t
                     from (1, the default: all of them). Why it exists: teacher-forced at low noise the
                     reference's own noisy latent already carries its style, while from pure noise the tables
                     must supply it. Read on the shipped bundle's HighKnees it changed nothing (docs/fidelity.md,
                     "The fit's draws at the noisy steps only"); it stays opt-in
    reference_fit_gate  False (the default): with ``reference_fit_steps`` > 0 every reference is fitted. True: only
                     a reference outside the styles f_ψ was trained on is fitted; one inside them (its f_θ embedding
                     within the bundle's ``style_prototypes`` threshold of a trained style's prototype,
                     models/prototypes.py) keeps f_ψ's factors, the paper's feed-forward method, which f_ψ learned
                     from every clip of that style rather than from the one clip (docs/design.md, "The
                     reference-fit gate"). Needs a bundle with style prototypes
    style_cfg        how a style row's guidance is mixed: "paper" (the default): the 3-way rule
                     v_u + w_text (v_t − v_u) + w_style (v_ts − v_t); "stylized": text CFG inside the stylized
                     model, v_us + w_text (v_ts − v_us), the unconditional branch under the style's FiLM too (as a
                     LoRA-adapted image model is guided), so the style is neither extrapolated nor pulled back by
                     the unstylized text direction; ``w_style`` is not read. Costs one more branch per style row
    w_text_stylized  the text weight of that stylized rule (None, the default: ``w_text``), so style rows can be
                     guided less than the rows without a style, whose ``w_text`` it leaves alone
    """

    # Written to shards only when set, so outputs made before it existed still resume (their sampler JSON is unchanged).
    WRITTEN_WHEN_SET = ("text_guidance_start", "guidance_space", "reference_fit_steps", "reference_fit_lr",
                        "reference_fit_batch", "reference_fit_seed", "reference_fit_prompt", "style_cfg",
                        "w_text_stylized", "reference_fit_prior", "reference_fit_until",
                        "reference_fit_noisiest", "reference_fit_gate")

    steps: int = 50
    w_text: float = 7.5
    w_style: float = 1.5
    style_guidance: bool = True
    guidance_lambda: float = 0.75
    guidance_start: float = 0.0
    guidance_end: float = 1.0
    text_guidance_start: float = 0.0
    eps: float = 1e-8
    constraint_lambda: float = 0.75
    root_weight: float = 1.0
    keyframe_weight: float = 1.0
    foot_lambda: float = 0.0
    steps_offset: int = 0
    inversion_condition: str = "uncond"
    guidance_rule: str = "paper"
    guidance_space: str = "latent"
    inversion_start: str = "reference"
    reference_fit_steps: int = 0
    reference_fit_lr: float = 1e-3
    reference_fit_batch: int = 4
    reference_fit_seed: int = 0
    reference_fit_prompt: str = "empty"
    reference_fit_prior: float = 0.0
    reference_fit_until: float = 1.0
    reference_fit_noisiest: float = 1.0
    reference_fit_gate: bool = False
    style_cfg: str = "paper"
    w_text_stylized: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.steps, int) or isinstance(self.steps, bool) or self.steps < 1:
            raise ValueError(f"SamplerConfig.steps: expected a positive int, found {self.steps!r}")
        if not 0.0 <= self.guidance_start <= self.guidance_end <= 1.0:
            raise ValueError(
                "SamplerConfig guidance window: expected 0 <= guidance_start <= guidance_end <= 1, "
                f"found start={self.guidance_start!r} end={self.guidance_end!r}")
        if not 0.0 <= self.text_guidance_start <= 1.0:
            raise ValueError(f"SamplerConfig.text_guidance_start: expected 0 <= start <= 1, "
                             f"found {self.text_guidance_start!r}")
        if self.eps <= 0:
            raise ValueError(f"SamplerConfig.eps: expected > 0, found {self.eps!r}")
        for name in ("guidance_lambda", "constraint_lambda", "root_weight", "keyframe_weight", "foot_lambda"):
            if getattr(self, name) < 0:
                raise ValueError(f"SamplerConfig.{name}: expected >= 0, found {getattr(self, name)!r}")
        if not isinstance(self.steps_offset, int) or self.steps_offset < 0:
            raise ValueError(f"SamplerConfig.steps_offset: expected an int >= 0, found {self.steps_offset!r}")
        for name, allowed in (("guidance_rule", _GUIDANCE_RULES), ("inversion_start", _INVERSION_STARTS),
                              ("guidance_space", _GUIDANCE_SPACES), ("reference_fit_prompt", _FIT_PROMPTS),
                              ("style_cfg", _STYLE_CFGS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"SamplerConfig.{name}: expected one of {allowed}, found {getattr(self, name)!r}")
        for name, low in (("reference_fit_steps", 0), ("reference_fit_batch", 1), ("reference_fit_seed", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ValueError(f"SamplerConfig.{name}: expected an int >= {low}, found {v!r}")
        if self.w_text_stylized is not None and (isinstance(self.w_text_stylized, bool)
                                                 or not isinstance(self.w_text_stylized, (int, float))
                                                 or not self.w_text_stylized >= 0):
            raise ValueError(f"SamplerConfig.w_text_stylized: expected None or a number >= 0, "
                             f"found {self.w_text_stylized!r}")
        if isinstance(self.reference_fit_prior, bool) or not isinstance(self.reference_fit_prior, (int, float)) \
                or not self.reference_fit_prior >= 0:
            raise ValueError(f"SamplerConfig.reference_fit_prior: expected a number >= 0, "
                             f"found {self.reference_fit_prior!r}")
        if isinstance(self.reference_fit_until, bool) or not isinstance(self.reference_fit_until, (int, float)) \
                or not 0.0 <= self.reference_fit_until <= 1.0:
            raise ValueError(f"SamplerConfig.reference_fit_until: expected a fraction 0 <= f <= 1, "
                             f"found {self.reference_fit_until!r}")
        if isinstance(self.reference_fit_noisiest, bool) \
                or not isinstance(self.reference_fit_noisiest, (int, float)) \
                or not 0.0 < self.reference_fit_noisiest <= 1.0:
            raise ValueError(f"SamplerConfig.reference_fit_noisiest: expected a fraction 0 < f <= 1, "
                             f"found {self.reference_fit_noisiest!r}")
        if not isinstance(self.reference_fit_gate, bool):
            raise ValueError(f"SamplerConfig.reference_fit_gate: expected true or false, "
                             f"found {self.reference_fit_gate!r}")
        if not self.reference_fit_lr > 0:
            raise ValueError(f"SamplerConfig.reference_fit_lr: expected > 0, found {self.reference_fit_lr!r}")
        if self.inversion_condition not in _INVERSION_CONDITIONS:
            raise ValueError(f"SamplerConfig.inversion_condition: expected one of {_INVERSION_CONDITIONS}, "
                             f"found {self.inversion_condition!r}")

    def fitted_steps(self) -> int:
        """How many of the reverse steps (from the noisiest) read a reference fit's tables (reference_fit_until)."""
        return int(round(self.reference_fit_until * self.steps))

    def fit_draw_levels(self) -> int:
        """How many of the sampler's timesteps, from the noisiest, a reference fit draws from (at least one)."""
        return max(1, int(round(self.reference_fit_noisiest * self.steps)))

    def text_weight_at(self, k: int) -> float:
        """The text CFG weight of step ``k`` (0 = noisiest): ``w_text``, or 1 before ``text_guidance_start``."""
        return self.w_text if k / self.steps >= self.text_guidance_start else 1.0

    def stylized_text_weight_at(self, k: int) -> float:
        """The text weight of a style row under ``style_cfg="stylized"`` at step ``k`` (``w_text_stylized`` or
        ``w_text``, and 1 before ``text_guidance_start`` as for every row)."""
        if self.w_text_stylized is None:
            return self.text_weight_at(k)
        return self.w_text_stylized if k / self.steps >= self.text_guidance_start else 1.0

    def guided_at(self, k: int) -> bool:
        """Whether step ``k`` (0 = noisiest) of ``steps`` lies in the guidance window."""
        frac = k / self.steps
        return self.guidance_start <= frac < self.guidance_end

