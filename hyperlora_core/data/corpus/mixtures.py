"""More training styles from the seen ones: blends of two seen styles' parameters, on 100STYLE's contents.

The paper's style encoder carries over to held-out styles better the more styles it trains on (52.7 % SRA
top-5 on unseen styles from 25 training styles; 100STYLE has 100). The embedded corpus has 20 seen styles, 16
clips each, and an adapter trained on them recognises unseen references at 41.8 % top-5 (docs/fidelity.md). A
blend gives the style encoder and the hypernetworks a style between and across the seen ones, so they learn
a style as a place in parameter space rather than one of 20 classes.

A blend of styles A and B with weights w_A, w_B (each drawn in ``WEIGHTS``) moves every numeric parameter
from the neutral person's value by
    w_A Δ_A + w_B Δ_B         where the two deviations point different ways (or one is zero),
    the larger of the two     where they point the same way,
so no parameter leaves the range the seen styles span (a crouch plus a forward bend does not fold the body
double). The arm mode is the one style's that is not "hang"; two styles that both set the arms (Zombie and
Aeroplane) are never paired. Only seen styles are blended: the unseen ones stay out of every stage.

Layout: :mod:`.style_contents`'s (the 100STYLE layout), with ``mixtures.json`` (the arguments and each
blend's parents and weights) written last. Blend k is named ``Mix<A><B>`` (letters only, as 100STYLE's BVH
names need), has label ``LABEL_OFFSET + k`` and clips with ids ``ID_BASE + 100 k + n``; clip n does content
code n mod 8, as the corpus's style clips do. Every clip is a pure function of (seed, k, n).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ...motion.features import joints_to_features
from .actions import CODE_ACTIONS, CONTENT_CODES
from .generate import clip_seed, generate_clip
from .pool import run_jobs
from .style_contents import seen_styles, write_index, write_marked_folder
from .styles import _NUMERIC, BOUNDS, STYLE_TABLE, StyleParams, style_mean
from .writer import STYLE_FRAMES, _save

MIXTURE_STREAM = 5  # clip_seed stream; 0-3 are the corpus writer's, 4 the style contents'
PLAN_STREAM = 6  # the draw of pairs and weights
WEIGHTS = (0.6, 1.0)
LABEL_OFFSET = 100  # beside the corpus's labels 0..26
ID_BASE = 900000
MAX_PER_STYLE = 100  # ids have room for 100 clips a blend
MARKER = "mixtures.json"


@dataclass(frozen=True)
class Blend:
    """One blended style: its name, label, parents and weights, and the parameter means they give."""

    name: str
    label: int
    parents: tuple[str, str]
    weights: tuple[float, float]

    @property
    def mean(self) -> StyleParams:
        return blend_mean(self.parents, self.weights)

    def to_dict(self) -> dict:
        return {"name": self.name, "label": self.label, "parents": list(self.parents),
                "weights": [round(w, 6) for w in self.weights]}


def _sets_arms(style: str) -> bool:
    return STYLE_TABLE[style].get("arm_mode", "hang") != "hang"


def blend_mean(parents: tuple[str, str], weights: tuple[float, float]) -> StyleParams:
    """The parameter means of a blend: each parameter's deviation from neutral combined as the module says."""
    neutral = style_mean("Neutral")
    a, b = (style_mean(p) for p in parents)
    values = {}
    for key in _NUMERIC:
        base = getattr(neutral, key)
        da, db = weights[0] * (getattr(a, key) - base), weights[1] * (getattr(b, key) - base)
        dev = da + db if da * db <= 0 else (da if abs(da) >= abs(db) else db)
        lo, hi = BOUNDS.get(key, (-np.inf, np.inf))
        values[key] = float(np.clip(base + dev, lo, hi))
    arm_mode = next((getattr(s, "arm_mode") for s in (a, b) if s.arm_mode != "hang"), "hang")
    return replace(neutral, arm_mode=arm_mode, **values)


def plan_blends(n_blends: int, seed: int = 0, styles: Sequence[str] | None = None,
                exclude: Iterable[Blend] = ()) -> list[Blend]:
    """``n_blends`` distinct pairs of seen, non-Neutral styles (never two that both set the arms) with weights.

    ``styles`` narrows the pool (to seen styles only); ``exclude`` leaves out the pairs of other blends (a probe's
    held-out blends are then never a training blend)."""
    unseen = sorted(set(styles or ()) - set(seen_styles()))
    if unseen:
        raise ValueError(f"styles: expected seen styles (the unseen ones stay out of every stage), found {unseen}")
    pool = [s for s in seen_styles() if s != "Neutral" and (styles is None or s in styles)]
    taken = {frozenset(b.parents) for b in exclude}
    pairs = [(a, b) for i, a in enumerate(pool) for b in pool[i + 1:]
             if not (_sets_arms(a) and _sets_arms(b)) and frozenset((a, b)) not in taken]
    if not 1 <= n_blends <= len(pairs):
        raise ValueError(f"n_blends: expected 1 to {len(pairs)} (the pairs of seen styles), found {n_blends}")
    rng = np.random.Generator(np.random.PCG64(clip_seed(seed, PLAN_STREAM, 0)))
    order = rng.permutation(len(pairs))[:n_blends]
    weights = rng.uniform(*WEIGHTS, size=(n_blends, 2))
    return [Blend(f"Mix{pairs[i][0]}{pairs[i][1]}", LABEL_OFFSET + k, pairs[i], (float(w[0]), float(w[1])))
            for k, (i, w) in enumerate(zip(order, weights))]


def _clip_seed(seed: int, k: int, n: int) -> np.random.SeedSequence:
    return clip_seed(seed, MIXTURE_STREAM, k * MAX_PER_STYLE + n)


def clip_plan(blend: Blend, k: int, n: int, seed: int) -> dict:
    """Content code, action, take, id and length of clip ``n`` of blend ``k``."""
    code = CONTENT_CODES[n % len(CONTENT_CODES)]
    choices = CODE_ACTIONS[code]
    take = n // len(CONTENT_CODES)
    lo, hi = STYLE_FRAMES
    length = int(np.random.Generator(np.random.PCG64(_clip_seed(seed, k, n).spawn(1)[0])).integers(lo, hi + 1))
    return {"style": blend.name, "code": code, "action": choices[take % len(choices)], "take": take,
            "label": blend.label, "id": f"{ID_BASE + MAX_PER_STYLE * k + n:06d}", "frames": length}


def _job(args: tuple) -> dict:
    root, seed, blend, k, n = args
    plan = clip_plan(blend, k, n, seed)
    clip = generate_clip(plan["action"], blend.name, _clip_seed(seed, k, n), n_frames=plan["frames"],
                         style_mean=blend.mean)
    _save(Path(root) / "new_joint_vecs" / f"{plan['id']}.npy", joints_to_features(clip.raw).astype(np.float64))
    return plan


def write_style_mixtures(out_dir: str | os.PathLike[str], n_blends: int, per_style: int = 12, seed: int = 0,
                         workers: int = 1, blends: Sequence[Blend] | None = None) -> dict:
    """Write the blends' clips whole (a sibling temporary renamed onto ``out_dir``), or use the complete folder.

    ``blends`` (default: :func:`plan_blends` of ``n_blends`` and ``seed``) gives the blends themselves. Returns the
    arguments marker. A folder of other arguments, or other files, is refused.
    """
    if not 2 <= per_style <= MAX_PER_STYLE:
        raise ValueError(f"per_style: expected 2 to {MAX_PER_STYLE} (a target needs a reference of its style; ids "
                         f"have room for {MAX_PER_STYLE} clips a blend), found {per_style}")
    blends = list(blends) if blends is not None else plan_blends(n_blends, seed)
    if len(blends) != n_blends:
        raise ValueError(f"blends: expected {n_blends} (n_blends), found {len(blends)}")
    wanted = {"n_blends": int(n_blends), "per_style": int(per_style), "seed": int(seed),
              "blends": [b.to_dict() for b in blends]}

    def fill(tmp: Path) -> None:
        (tmp / "new_joint_vecs").mkdir(parents=True)
        jobs = [(str(tmp), seed, b, k, n) for k, b in enumerate(blends) for n in range(per_style)]
        write_index(tmp, sorted(run_jobs(jobs, _job, workers), key=lambda p: p["id"]), tuple(b.name for b in blends))

    return write_marked_folder(out_dir, MARKER, wanted, fill, what="style mixtures")
