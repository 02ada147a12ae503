"""The plan: stable ids, seeds shared across styles, a lazy cross product, deterministic shards."""
from __future__ import annotations

import time

import numpy as np
import pytest

from hyperlora_core.data.arrays import is_safe_id
from hyperlora_core.pipeline.plan import AugmentPlan, TransferPlan, clip_frames, stable_int
from hyperlora_core.pipeline.sources import Prompt, SourceClip, StyleRef


def _prompts(n: int) -> list[Prompt]:
    return [Prompt(f"{i:06d}#0", f"a person does thing {i}.", 60 + i, "test") for i in range(n)]


def _styles(n: int) -> list[StyleRef]:
    return [StyleRef(f"style{i}", f"Label{i}", np.zeros((48, 263), np.float32), "test") for i in range(n)]


def test_index_order_is_prompt_then_style_then_variant():
    plan = AugmentPlan(_prompts(3), _styles(4), variants=2, shard_size=5)
    assert len(plan) == 24 and plan.n_shards == 5
    t = plan.task(13)  # 13 = 1 * 8 + 2 * 2 + 1
    assert (t.prompt_id, t.style_id, t.variant) == ("000001#0", "style2", 1)
    assert [t.index for t in plan.shard_tasks(4)] == [20, 21, 22, 23]
    assert [t.shard for t in plan.tasks()] == [i // 5 for i in range(24)]


def test_ids_are_stable_across_plans_and_unique_within_one():
    small = AugmentPlan(_prompts(2), _styles(2), variants=2)
    big = AugmentPlan(_prompts(5), _styles(3), variants=3, shard_size=7)
    by_triple = {(t.prompt_id, t.style_id, t.variant): t.clip_id for t in big.tasks()}
    for t in small.tasks():
        assert by_triple[(t.prompt_id, t.style_id, t.variant)] == t.clip_id
    ids = [t.clip_id for t in big.tasks()]
    assert len(set(ids)) == len(ids) and all(0 <= i < 2**63 for i in ids)
    assert all(is_safe_id(t.name) for t in big.tasks())


def test_every_style_of_a_prompt_variant_starts_from_the_same_seed():
    plan = AugmentPlan(_prompts(2), _styles(3), variants=2, seed=7)
    seeds = {}
    for t in plan.tasks():
        seeds.setdefault((t.prompt_id, t.variant), set()).add(t.seed)
    assert all(len(s) == 1 for s in seeds.values()) and len({next(iter(s)) for s in seeds.values()}) == 4
    other = AugmentPlan(_prompts(2), _styles(3), variants=2, seed=8)
    assert other.task(0).seed != plan.task(0).seed


def test_unstylized_slot_and_lengths():
    plan = AugmentPlan(_prompts(1), _styles(2), variants=1, include_unstylized=True, frames=None, default_frames=120)
    assert [t.style_id for t in plan.tasks()] == ["style0", "style1", None]
    assert plan.task(2).name.endswith("__-__v0") or "-" in plan.task(2).name
    assert plan.task(0).frames == 60  # the prompt's own length, a multiple of 4
    assert clip_frames(None, 121) == 120 and clip_frames(500, 0) == 196 and clip_frames(3, 0) == 16
    fixed = AugmentPlan(_prompts(2), _styles(1), variants=1, frames=99)
    assert {t.frames for t in fixed.tasks()} == {96}


def test_the_full_humanml3d_by_100style_product_is_never_materialised():
    started = time.perf_counter()
    plan = AugmentPlan(_prompts(45_000), _styles(100), variants=4, shard_size=256)
    assert len(plan) == 18_000_000 and plan.n_shards == 70_313
    last = plan.task(len(plan) - 1)
    assert (last.prompt_id, last.style_id, last.variant) == ("044999#0", "style99", 3)
    assert len(plan.shard_tasks(plan.n_shards - 1)) == 18_000_000 - 70_312 * 256
    assert time.perf_counter() - started < 5.0
    with pytest.raises(IndexError):
        plan.task(len(plan))


def test_transfer_plan_uses_each_source_caption_unless_a_text_is_given():
    sources = [SourceClip("a", "a person walks.", 80, "npy:a"), SourceClip("b", None, 200, "npy:b"),
               SourceClip("c", "a person walks.", 64, "npy:c")]
    plan = TransferPlan(sources, _styles(2))
    assert len(plan) == 6 and [t.prompt for t in plan.tasks()][:3] == ["a person walks.", "a person walks.", ""]
    assert plan.texts() == ["a person walks.", ""]
    assert [plan.task(i).text_index for i in range(6)] == [0, 0, 1, 1, 0, 0]
    assert plan.task(2).frames == 196 and plan.task(0).seed == -1 and plan.task(5).source_id == "c"
    fixed = TransferPlan(sources, _styles(1), text="a person dances.")
    assert {t.prompt for t in fixed.tasks()} == {"a person dances."}


def test_stable_int_is_a_pure_function_of_its_parts():
    assert stable_int("a", 1) == stable_int("a", 1) != stable_int("a", 2)


def test_random_pairing_gives_each_prompt_variant_one_style_drawn_from_the_seed():
    plan = AugmentPlan(_prompts(40), _styles(5), variants=2, pairing="random", seed=3)
    assert len(plan) == 80
    tasks = list(plan.tasks())
    assert [(t.prompt_id, t.variant) for t in tasks[:4]] == [("000000#0", 0), ("000000#0", 1), ("000001#0", 0),
                                                              ("000001#0", 1)]
    assert len({t.style_id for t in tasks}) == 5  # every style gets used over 80 draws
    again = AugmentPlan(_prompts(40), _styles(5), variants=2, pairing="random", seed=3)
    assert [t.style_id for t in again.tasks()] == [t.style_id for t in tasks]
    product = AugmentPlan(_prompts(40), _styles(5), variants=2, seed=3)
    by_triple = {(t.prompt_id, t.style_id, t.variant): t for t in product.tasks()}
    for t in tasks:  # a random pair is the same clip (id, seed) as in the full product
        twin = by_triple[(t.prompt_id, t.style_id, t.variant)]
        assert (twin.clip_id, twin.seed, twin.name) == (t.clip_id, t.seed, t.name)
    with pytest.raises(ValueError):
        AugmentPlan(_prompts(1), _styles(1), variants=1, pairing="zip")
