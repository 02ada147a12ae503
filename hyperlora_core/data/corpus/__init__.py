"""The embedded procedural motion corpus: a HumanML3D-layout dataset and a 100STYLE-layout style set.

Neither dataset can be downloaded everywhere, so the project synthesises both: parametric actions
(walks, runs, sidesteps, turns, jumps, kicks, squats, waves, punches...) performed by parametric
styles (Crouched, Zombie, LimpLeft, Robot...), built on the exact target skeleton with planted feet,
turned into 263-d features by the same code that processes real data, and captioned in HumanML3D's
voice. Modules: ``kinematics`` (pose assembly, IK), ``gait`` (footsteps, root height), ``styles``,
``arms``, ``locomotion`` and ``gestures`` (the actions), ``compose`` (style x content),
``captions``, ``generate`` (one clip) and ``writer`` (the dataset folders).
"""
from .actions import ACTION_NAMES, ACTIONS, CODE_ACTIONS, CONTENT_CODES, WALKING
from .generate import Clip, clip_seed, generate_clip
from .styles import STYLE_NAMES, UNSEEN_STYLES, StyleParams, sample_style, style_mean
from .writer import DEFAULT_CLIPS, DEFAULT_STYLE_CLIPS, CorpusSummary, content_plan, style_plan, write_corpus

__all__ = [
    "ACTIONS", "ACTION_NAMES", "CODE_ACTIONS", "CONTENT_CODES", "WALKING", "Clip", "clip_seed", "generate_clip",
    "STYLE_NAMES", "UNSEEN_STYLES", "StyleParams", "sample_style", "style_mean",
    "DEFAULT_CLIPS", "DEFAULT_STYLE_CLIPS", "CorpusSummary", "content_plan", "style_plan", "write_corpus",
]
