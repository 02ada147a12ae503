"""Diffusion: the DDIM v-prediction schedule, the stylized sampler (3-way CFG over 3B rows with
precomputed per-step FiLM tables, style-encoder guidance, constraint guidance), DDIM inversion for
style transfer, and bundle-level ``generate`` / ``transfer``. Schedulers and samplers hold no
network weights; they drive the models of ``hyperlora_core.models`` through docs/model_interfaces.md.
"""
from .config import SamplerConfig
from .constraints import ConstraintGuide, MotionConstraints, constraint_losses, decode_latents
from .generate import (GenerationResult, encode_motion, encode_style_refs, fitted_references, generate, make_sampler,
                       round_lengths)
from .guidance import cfg3_combine, cfg_combine, normalized_step, style_guidance_grad, style_loss
from .inversion import ddim_invert, transfer
from .sampler import SampleOutput, StylizedSampler, initial_noise, lengths_to_mask
from .schedule import DDIMSchedule

__all__ = [
    "SamplerConfig", "DDIMSchedule",
    "StylizedSampler", "SampleOutput", "initial_noise", "lengths_to_mask",
    "cfg_combine", "cfg3_combine", "normalized_step", "style_guidance_grad", "style_loss",
    "ConstraintGuide", "MotionConstraints", "constraint_losses", "decode_latents",
    "ddim_invert", "transfer",
    "GenerationResult", "generate", "encode_motion", "encode_style_refs", "fitted_references", "make_sampler",
    "round_lengths",
]
