"""One clip from (action, style, seed): joints on the target skeleton, its features and captions.

``generate_clip`` is a pure function of its arguments: the seed fixes the style sample, the action
parameters, the length (unless given) and every random wiggle, so a clip never depends on which
other clips are generated. ``clip_seed`` derives a clip's seed from the corpus seed and the clip's
index with ``numpy.random.SeedSequence``, so clip *k* is the same whether 5 or 5,000 are written.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ...motion.features import canonicalize
from ...motion.skeleton import FPS
from .actions import get_action
from .captions import make_captions
from .compose import compose
from .context import ClipContext
from .kinematics import assemble
from .styles import StyleParams, sample_params, sample_style

CONTENT_STREAM, STYLE_STREAM = 0, 1


def clip_seed(corpus_seed: int, stream: int, index: int) -> np.random.SeedSequence:
    """The seed of clip ``index`` of a stream (content or style clips) of a corpus."""
    return np.random.SeedSequence(entropy=int(corpus_seed), spawn_key=(int(stream), int(index)))


def robot_time(t: np.ndarray, tick: float, hold: float = 0.35) -> np.ndarray:
    """A staircase warp of time: the motion moves at constant pace in ``1 - hold`` of every tick and
    freezes for the rest (abrupt starts and stops, as a robot dance does)."""
    if tick <= 0:
        return t
    u = t * tick
    k = np.floor(u)
    return (k + np.clip((u - k) / (1.0 - hold), 0.0, 1.0)) / tick


@dataclass
class Clip:
    """A generated clip: ``raw`` (T, 22, 3) joints as synthesised, its captions and parameters.

    ``joints`` are the canonical joints (floor at 0, frame-0 root at the origin, facing +z), computed
    on first use; ``joints_to_features(raw)`` canonicalises by itself, so the writer never needs them.
    """

    action: str
    style: str
    raw: np.ndarray
    captions: list[str]
    params: dict
    style_params: StyleParams

    @cached_property
    def joints(self) -> np.ndarray:
        return canonicalize(self.raw)


def generate_clip(action: str, style: str = "Neutral", seed: int | np.random.SeedSequence = 0,
                  n_frames: int | None = None, n_captions: int = 3, style_mean: StyleParams | None = None) -> Clip:
    """Synthesise one clip of ``action`` in ``style``; ``n_frames`` defaults to a draw from the action's range.

    ``style_mean``, when given, replaces the table's means (``style`` is then only the clip's name for it).
    """
    spec = get_action(action)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    rng = np.random.Generator(np.random.PCG64(ss))
    style_params = sample_style(style, rng) if style_mean is None else sample_params(style_mean, rng)
    params = spec.sample(rng)
    if n_frames is None:
        lo, hi = spec.frames
        n_frames = int(rng.integers(lo, hi + 1))
    if n_frames < 2:
        raise ValueError(f"n_frames: expected at least 2, found {n_frames}")
    t = np.arange(n_frames) / FPS
    tau = robot_time(t, style_params.tick)
    ctx = ClipContext(rng, style_params, n_frames, tau, params)
    raw = assemble(compose(ctx, spec.build(ctx)))
    # Captions draw from their own stream (a child key of the clip's seed), so rewording never moves a joint.
    text_ss = np.random.SeedSequence(entropy=ss.entropy, spawn_key=tuple(ss.spawn_key) + (7,))
    captions = make_captions(action, params, np.random.Generator(np.random.PCG64(text_ss)), n_captions)
    return Clip(action, style, raw, captions, params, style_params)
