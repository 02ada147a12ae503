"""The plan of a batch job (docs/design.md §5 step 1): stable ids, deterministic seeds, shards — lazily.

An augment job is the cross product prompts × style slots × variants; a transfer job is sources ×
style slots. Plan index ``i`` maps to its (prompt|source, style, variant) by integer arithmetic, so
the product (≈45k × 100 × k for HumanML3D × 100STYLE) is never materialised: a shard asks only for
its own index range. Variant is the fastest axis, then style, so one sampler batch mixes styles.

* ``clip_id`` — 63-bit blake2b of (job, prompt/source id, style id, variant): the same triple has the
  same id in any run, whatever else the config takes.
* ``seed`` — 63-bit blake2b of (base seed, prompt id, variant): every style of one (prompt, variant)
  starts from the same noise, so a dataset's styles are comparable clip for clip; it depends on
  nothing but the seed and the ids (never on batch composition or worker count).
* shard ``k`` holds the plan indices ``[k·shard_size, (k+1)·shard_size)``.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Iterator, Sequence

from ..arrays import safe_name
from ..motion.skeleton import MAX_FRAMES
from .sources import Prompt, SourceClip, StyleRef

_UNIT = 4  # the VAE's temporal downsampling: clip lengths are multiples of it
MIN_CLIP_FRAMES = 16


def stable_int(*parts: object) -> int:
    """A non-negative 63-bit integer from the parts' text (fits Parquet int64 and torch seeds)."""
    digest = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") & (2**63 - 1)


def clip_frames(wanted: int | None, default: int) -> int:
    """A clip length: the wanted (or default) frame count, within [16, 196], rounded down to a multiple of 4."""
    n = int(default if wanted is None else wanted)
    n = max(MIN_CLIP_FRAMES, min(MAX_FRAMES, n))
    return n // _UNIT * _UNIT


@dataclass(frozen=True)
class StyleSlot:
    """A style axis entry without its motion (workers read the embedding and FiLM tables from the cache)."""

    id: str | None  # None: the unstylized slot
    label: str | None
    cache_key: str | None


@dataclass(frozen=True)
class ClipTask:
    """One planned clip."""

    index: int
    shard: int
    clip_id: int
    name: str
    job: str
    prompt_id: str
    prompt: str
    style: int  # index into the plan's style slots
    text_index: int  # index into ``plan.texts()`` (the text precompute's order)
    style_id: str | None
    style_label: str | None
    source_id: str | None
    source: int  # index into the plan's sources, -1 for augment
    variant: int
    seed: int  # -1 for transfer (the start is the inverted source)
    frames: int


class Plan:
    """Shared shape of both plans: ``len(plan)`` clips in ``n_shards`` shards of ``shard_size``."""

    job = "plan"

    def __init__(self, n_clips: int, shard_size: int):
        if shard_size < 1:
            raise ValueError(f"shard_size: expected >= 1, found {shard_size}")
        self.n_clips = int(n_clips)
        self.shard_size = int(shard_size)

    def __len__(self) -> int:
        return self.n_clips

    @property
    def n_shards(self) -> int:
        return -(-self.n_clips // self.shard_size)

    def shard_range(self, k: int) -> range:
        if not 0 <= k < self.n_shards:
            raise IndexError(f"shard {k} outside 0..{self.n_shards - 1}")
        return range(k * self.shard_size, min(self.n_clips, (k + 1) * self.shard_size))

    def shard_tasks(self, k: int) -> list[ClipTask]:
        return [self.task(i) for i in self.shard_range(k)]

    def tasks(self) -> Iterator[ClipTask]:
        for i in range(self.n_clips):
            yield self.task(i)

    def task(self, i: int) -> ClipTask:  # pragma: no cover - abstract
        raise NotImplementedError

    def texts(self) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def source_locator(self, task: ClipTask) -> str | None:
        """Where the clip to restyle lives (a transfer's source); None for a clip sampled from noise."""
        return None


def _slots(styles: Sequence[StyleRef], keys: Sequence[str] | None, unstylized: bool) -> list[StyleSlot]:
    keys = list(keys) if keys is not None else [None] * len(styles)
    if len(keys) != len(styles):
        raise ValueError(f"{len(keys)} cache keys for {len(styles)} style references")
    slots = [StyleSlot(s.id, s.label, k) for s, k in zip(styles, keys)]
    if unstylized:
        slots.append(StyleSlot(None, None, None))
    return slots


def _clip_name(*parts: object) -> str:
    return safe_name("__".join(str(p) for p in parts))


class AugmentPlan(Plan):
    """Every prompt × every style slot × ``variants`` seeds (``pairing="product"``), or every prompt ×
    ``variants`` with one style slot each, drawn from (seed, prompt id, variant) (``pairing="random"``:
    the paper's evaluation pairs each test prompt with a random test style)."""

    job = "augment"

    def __init__(self, prompts: Sequence[Prompt], styles: Sequence[StyleRef], variants: int, *, seed: int = 0,
                 frames: int | None = None, default_frames: int = 120, include_unstylized: bool = False,
                 shard_size: int = 64, style_keys: Sequence[str] | None = None, pairing: str = "product"):
        if variants < 1:
            raise ValueError(f"variants: expected >= 1, found {variants}")
        if pairing not in ("product", "random"):
            raise ValueError(f"pairing: expected 'product' or 'random', found {pairing!r}")
        self.pairing = pairing
        self.prompts = [Prompt(p.id, p.text, p.frames, p.origin) for p in prompts]
        self.styles = _slots(styles, style_keys, include_unstylized)
        if not self.prompts or not self.styles:
            raise ValueError(f"an augment plan needs prompts and styles, found {len(self.prompts)} and {len(self.styles)}")
        self.variants = int(variants)
        self.seed = int(seed)
        self.frames = frames
        self.default_frames = int(default_frames)
        per_prompt = self.variants * (len(self.styles) if pairing == "product" else 1)
        super().__init__(len(self.prompts) * per_prompt, shard_size)

    def texts(self) -> list[str]:
        """Prompt texts in prompt order (a clip's ``text_index`` is its prompt's index)."""
        return [p.text for p in self.prompts]

    def task(self, i: int) -> ClipTask:
        if not 0 <= i < self.n_clips:
            raise IndexError(f"clip {i} outside 0..{self.n_clips - 1}")
        if self.pairing == "product":
            p, rest = divmod(i, len(self.styles) * self.variants)
            s, v = divmod(rest, self.variants)
        else:
            p, v = divmod(i, self.variants)
            s = stable_int("pair", self.seed, self.prompts[p].id, v) % len(self.styles)
        prompt, slot = self.prompts[p], self.styles[s]
        style_part = slot.id if slot.id is not None else "-"
        wanted = self.frames if self.frames is not None else prompt.frames
        return ClipTask(
            index=i, shard=i // self.shard_size, clip_id=stable_int(self.job, prompt.id, style_part, v),
            name=_clip_name(prompt.id, style_part, f"v{v}"), job=self.job, prompt_id=prompt.id, prompt=prompt.text,
            style=s, text_index=p, style_id=slot.id, style_label=slot.label, source_id=None, source=-1, variant=v,
            seed=stable_int("seed", self.seed, prompt.id, v), frames=clip_frames(wanted, self.default_frames))


class TransferPlan(Plan):
    """Every source clip × every style slot; the target text is ``text`` or the source's own caption."""

    job = "transfer"

    def __init__(self, sources: Sequence[SourceClip], styles: Sequence[StyleRef], *, text: str | None = None,
                 include_unstylized: bool = False, shard_size: int = 64, style_keys: Sequence[str] | None = None):
        self.sources = list(sources)
        self.styles = _slots(styles, style_keys, include_unstylized)
        if not self.sources or not self.styles:
            raise ValueError(f"a transfer plan needs sources and styles, found {len(self.sources)} and {len(self.styles)}")
        self.text = text
        self._positions: dict[str, int] | None = None
        super().__init__(len(self.sources) * len(self.styles), shard_size)

    def target_text(self, source: SourceClip) -> str:
        if self.text is not None:
            return self.text
        return source.caption or ""

    def sources_without_text(self) -> list[str]:
        """Ids of the sources restyled under the empty prompt: no ``text`` given and no caption of their own."""
        return [] if self.text is not None else [s.id for s in self.sources if not s.caption]

    def task(self, i: int) -> ClipTask:
        if not 0 <= i < self.n_clips:
            raise IndexError(f"clip {i} outside 0..{self.n_clips - 1}")
        n, s = divmod(i, len(self.styles))
        src, slot = self.sources[n], self.styles[s]
        style_part = slot.id if slot.id is not None else "-"
        text = self.target_text(src)
        # The prompt id names the target text, so identical captions share one cached encoding.
        prompt_id = "text-" + hashlib.blake2b(text.encode(), digest_size=6).hexdigest()
        return ClipTask(
            index=i, shard=i // self.shard_size, clip_id=stable_int(self.job, src.id, style_part, 0),
            name=_clip_name(src.id, style_part), job=self.job, prompt_id=prompt_id, prompt=text, style=s,
            text_index=self._text_positions()[text], style_id=slot.id, style_label=slot.label, source_id=src.id,
            source=n, variant=0, seed=-1, frames=clip_frames(src.frames, src.frames))

    def _text_positions(self) -> dict[str, int]:
        if self._positions is None:
            self._positions = {}
            for src in self.sources:
                self._positions.setdefault(self.target_text(src), len(self._positions))
        return self._positions

    def source_locator(self, task: ClipTask) -> str | None:
        return self.sources[task.source].locator

    def texts(self) -> list[str]:
        """The distinct target texts, in first-use order (what the text precompute encodes)."""
        return list(self._text_positions())
