"""Previews of a run's clips: which rows to show and what to show beside each (docs/design.md §5, Outputs).

A generated clip is shown with what it should be compared against:

* its **style reference** (augment and transfer), found again from the run's manifest config: the style
  source is re-read the way the job read it and the reference with the row's ``style_id`` is taken;
* its **source clip** (transfer), the clip that was restyled;
* the **same-seed unstylized clip** (augment runs with ``include_unstylized``): the row with the same
  prompt, variant and seed and no style, so the difference is the style alone.

Inputs that moved or changed since the run are reported, never fatal: the generated clip is always drawn.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import InputError
from ..fileio import read_json
from ..motion import features_to_joints
from ..shards.read import ShardArrays
from ..shards.write import MANIFEST_FILE
from ..viz.compare import Panel
from .config import AugmentConfig, TransferConfig
from .sources import load_sources, load_styles, read_source_features

Log = Callable[[str], None]


@dataclass
class Comparison:
    """The panels of one preview (generated clip first) and what could not be shown, with why."""

    row: int
    name: str
    panels: list[Panel]
    missing: list[str] = field(default_factory=list)


def select_rows(arrays: ShardArrays, source: str, clip: str | None = None, sample: int | None = None,
                style: str | None = None, seed: int = 0) -> list[int]:
    """Row indices to preview: the row whose clip id or name is ``clip``, or ``sample`` rows drawn with
    ``seed`` (stylized rows, of style label ``style`` when given), in row order."""
    if (clip is None) == (sample is None):
        raise InputError("render", "choose what to draw", expected="exactly one of --clip ID and --sample N",
                         found="both" if clip is not None else "neither")
    if clip is not None:
        hits = [i for i in range(len(arrays)) if arrays.names[i] == clip or str(int(arrays.clip_id[i])) == clip]
        if not hits:
            raise InputError(source, "no such clip", field="--clip", expected="a clip id or name of the run",
                             found=repr(clip))
        return hits[:1]
    if sample < 1:
        raise InputError("--sample", "bad count", expected="a positive number of clips", found=repr(sample))
    pool = [i for i in range(len(arrays)) if arrays.style_ids[i] is not None]
    if style is not None:
        labels = sorted({arrays.style_labels[i] or "" for i in pool} - {""})
        pool = [i for i in pool if arrays.style_labels[i] == style]
        if not pool:
            raise InputError(source, "no clips of that style", field="--style",
                             expected="one of " + (", ".join(labels) or "(no labelled styles)"), found=repr(style))
    if not pool:
        pool = list(range(len(arrays)))  # an unstylized-only run: preview what there is
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(pool), size=min(sample, len(pool)), replace=False)
    return sorted(pool[k] for k in chosen)


class _Inputs:
    """The run's style references and sources, read back from its manifest config on first use."""

    def __init__(self, out: str, log: Log):
        self.out, self.log = out, log
        self.cfg = None
        self.problem: str | None = None
        try:
            where = f"{str(out).rstrip('/')}/{MANIFEST_FILE}"
            manifest = read_json(where, what="a run manifest")
            if manifest is None:
                self.problem = "the run has no manifest.json (its inputs are unknown)"
            else:
                cls = TransferConfig if manifest.get("job") == "transfer" else AugmentConfig
                config = {k: v for k, v in (manifest.get("config") or {}).items()
                          if k in cls.__dataclass_fields__}
                self.cfg = cls.from_dict(config, source=where)
        except (InputError, ValueError, TypeError) as err:
            self.problem = f"its manifest config cannot be read: {err}"
        self._styles: dict[str, np.ndarray] | None = None
        self._sources: dict[str, str] | None = None

    def style(self, style_id: str) -> np.ndarray | str:
        """The reference's joints, or why it cannot be shown."""
        if self.cfg is None:
            return self.problem or "unknown inputs"
        if self._styles is None:
            self._styles = {}
            try:
                refs, _ = load_styles(self.cfg.style_source, self.cfg.style_split, self.cfg.styles, corpus=self.cfg.corpus,
                                      min_frames=self.cfg.min_style_frames, skip_bad=True, log=self.log,
                                      labels=self.cfg.style_labels)
                self._styles = {r.id: r.features for r in refs}
            except (InputError, OSError) as err:
                self.problem = f"the style source {self.cfg.style_source!r} cannot be read: {err}"
        if style_id not in self._styles:
            return self.problem or f"reference {style_id!r} is no longer in {self.cfg.style_source!r}"
        return features_to_joints(self._styles[style_id])

    def source(self, source_id: str) -> np.ndarray | str:
        if not isinstance(self.cfg, TransferConfig):
            return self.problem or "not a transfer run"
        if self._sources is None:
            self._sources = {}
            try:
                clips, _ = load_sources(self.cfg.source, self.cfg.source_split, self.cfg.sources,
                                        corpus=self.cfg.corpus, skip_bad=True, log=self.log)
                self._sources = {c.id: c.locator for c in clips}
            except (InputError, OSError) as err:
                self.problem = f"the source {self.cfg.source!r} cannot be read: {err}"
        if source_id not in self._sources:
            return self.problem or f"source {source_id!r} is no longer in {self.cfg.source!r}"
        try:
            return features_to_joints(read_source_features(self._sources[source_id]))
        except InputError as err:
            return str(err)


def _unstylized_twin(arrays: ShardArrays, i: int) -> int | None:
    for k in range(len(arrays)):
        if (arrays.style_ids[k] is None and k != i and arrays.prompt_ids[k] == arrays.prompt_ids[i]
                and arrays.variants[k] == arrays.variants[i] and arrays.seeds[k] == arrays.seeds[i]):
            return k
    return None


def comparisons(out: str, arrays: ShardArrays, rows: list[int], log: Log = lambda _: None) -> list[Comparison]:
    """For each row: generated clip, then its source (transfer), reference and same-seed unstylized clip."""
    inputs = _Inputs(out, log)
    result = []
    for i in rows:
        label = arrays.style_labels[i] or arrays.style_ids[i]
        panels = [Panel(f"generated{f' ({label})' if label else ''}", arrays.joints[i])]
        missing: list[str] = []
        if arrays.source_ids[i] is not None:
            got = inputs.source(arrays.source_ids[i])
            (panels.append(Panel("source", got)) if isinstance(got, np.ndarray) else missing.append(f"source: {got}"))
        if arrays.style_ids[i] is not None:
            got = inputs.style(arrays.style_ids[i])
            (panels.append(Panel(f"reference{f' ({label})' if label else ''}", got)) if isinstance(got, np.ndarray)
             else missing.append(f"reference: {got}"))
        twin = _unstylized_twin(arrays, i) if arrays.style_ids[i] is not None and arrays.seeds[i] >= 0 else None
        if twin is not None:
            panels.append(Panel("unstylized, same seed", arrays.joints[twin]))
        result.append(Comparison(i, arrays.names[i], panels, missing))
    return result
