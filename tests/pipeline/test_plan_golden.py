"""Golden plans: clip ids, seeds, names and every task field pinned to the values users already hold.

Clip ids and seeds are promises (a dataset's ids stay valid across versions; styles of one prompt share a
seed). Changing any value here on purpose means a new plan version in docs/design.md §5, not an edit."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hyperlora_core.pipeline.plan import AugmentPlan, StyleSlot, TransferPlan, stable_int
from hyperlora_core.pipeline.sources import Prompt, SourceClip, StyleRef

PROMPTS = [Prompt("000001#0", "a person walks forward", None, "x"), Prompt("000002#1", "a man jumps", 83, "x")]
STYLES = [StyleRef("010000", "Zombie", np.zeros((41, 263), np.float32), "x"),
          StyleRef("020000", "Crouched", np.zeros((41, 263), np.float32), "x")]
SOURCES = [SourceClip("clipA", "a person waves", 100, "npy:/a.npy"), SourceClip("clipB", None, 250, "npy:/b.npy")]

# (index, shard, clip_id, name, job, prompt_id, prompt, style, text_index, style_id, style_label, source_id,
#  source, variant, seed, frames)
AUGMENT = [(0, 0, 5655837550773297096, '000001_0__010000__v0', 'augment', '000001#0', 'a person walks forward', 0, 0, '010000', 'Zombie', None, -1, 0, 736958387032368870, 120), (1, 0, 7534417137519477666, '000001_0__010000__v1', 'augment', '000001#0', 'a person walks forward', 0, 0, '010000', 'Zombie', None, -1, 1, 5025274970674231799, 120), (2, 0, 4986095468540325020, '000001_0__020000__v0', 'augment', '000001#0', 'a person walks forward', 1, 0, '020000', 'Crouched', None, -1, 0, 736958387032368870, 120), (3, 1, 4762269431452181340, '000001_0__020000__v1', 'augment', '000001#0', 'a person walks forward', 1, 0, '020000', 'Crouched', None, -1, 1, 5025274970674231799, 120), (4, 1, 1895791069551348319, '000001_0__-__v0', 'augment', '000001#0', 'a person walks forward', 2, 0, None, None, None, -1, 0, 736958387032368870, 120), (5, 1, 3410795904310505935, '000001_0__-__v1', 'augment', '000001#0', 'a person walks forward', 2, 0, None, None, None, -1, 1, 5025274970674231799, 120), (6, 2, 9106950720172549512, '000002_1__010000__v0', 'augment', '000002#1', 'a man jumps', 0, 1, '010000', 'Zombie', None, -1, 0, 5587583492730507193, 80), (7, 2, 9087204396181271087, '000002_1__010000__v1', 'augment', '000002#1', 'a man jumps', 0, 1, '010000', 'Zombie', None, -1, 1, 8948418657233692907, 80), (8, 2, 6287970609078032022, '000002_1__020000__v0', 'augment', '000002#1', 'a man jumps', 1, 1, '020000', 'Crouched', None, -1, 0, 5587583492730507193, 80), (9, 3, 372490846418747078, '000002_1__020000__v1', 'augment', '000002#1', 'a man jumps', 1, 1, '020000', 'Crouched', None, -1, 1, 8948418657233692907, 80), (10, 3, 5702444144952816734, '000002_1__-__v0', 'augment', '000002#1', 'a man jumps', 2, 1, None, None, None, -1, 0, 5587583492730507193, 80), (11, 3, 3674946515738016938, '000002_1__-__v1', 'augment', '000002#1', 'a man jumps', 2, 1, None, None, None, -1, 1, 8948418657233692907, 80)]

TRANSFER = [(0, 0, 5676964373017460529, 'clipA__010000', 'transfer', 'text-012f6d85049c', 'a person waves', 0, 0, '010000', 'Zombie', 'clipA', 0, 0, -1, 100), (1, 0, 7342371156647420486, 'clipA__-', 'transfer', 'text-012f6d85049c', 'a person waves', 1, 0, None, None, 'clipA', 0, 0, -1, 100), (2, 1, 8008478741638845573, 'clipB__010000', 'transfer', 'text-ddd9c40767f9', '', 0, 1, '010000', 'Zombie', 'clipB', 1, 0, -1, 196), (3, 1, 7946299816019964195, 'clipB__-', 'transfer', 'text-ddd9c40767f9', '', 1, 1, None, None, 'clipB', 1, 0, -1, 196)]

RANDOM = [('000001#0', 0, 2, '030000', 7408058109255540440, 8077730505691440523), ('000001#0', 1, 0, '010000', 7534417137519477666, 2803049712478497821), ('000002#1', 0, 2, '030000', 1444992256135791007, 2777236055829259384), ('000002#1', 1, 2, '030000', 2120140426450941869, 8545730626034666765), ('p3', 0, 0, '010000', 3310119921026331233, 1290229286928621837), ('p3', 1, 2, '030000', 251476581431580937, 1391226933954118608)]


def _rows(plan):
    return [dataclasses.astuple(plan.task(i)) for i in range(len(plan))]


def test_an_augment_plan_gives_every_clip_its_pinned_id_seed_name_and_length():
    plan = AugmentPlan(PROMPTS, STYLES, 2, seed=7, include_unstylized=True, shard_size=3, style_keys=["k1", "k2"])
    assert (len(plan), plan.n_shards) == (12, 4)
    assert _rows(plan) == AUGMENT
    assert plan.styles == [StyleSlot("010000", "Zombie", "k1"), StyleSlot("020000", "Crouched", "k2"),
                           StyleSlot(None, None, None)]
    assert [t.index for t in plan.tasks()] == list(range(12))


def test_random_pairing_draws_each_prompts_style_from_its_seed_and_id():
    prompts = PROMPTS + [Prompt("p3", "kicks", 60, "x")]
    styles = STYLES + [StyleRef("030000", "Old", np.zeros((41, 263), np.float32), "x")]
    plan = AugmentPlan(prompts, styles, 2, pairing="random")
    assert [(t.prompt_id, t.variant, t.style, t.style_id, t.clip_id, t.seed) for t in plan.tasks()] == RANDOM
    assert [t.style for t in plan.tasks()] == [stable_int("pair", 0, t.prompt_id, t.variant) % 3 for t in plan.tasks()]


def test_a_transfer_plan_pins_ids_and_names_per_source_and_style_and_shares_equal_texts():
    plan = TransferPlan(SOURCES, STYLES[:1], include_unstylized=True, shard_size=2)
    assert _rows(plan) == TRANSFER
    assert plan.texts() == ["a person waves", ""] and plan.sources_without_text() == ["clipB"]
    given = TransferPlan(SOURCES, STYLES[:1], text="walk like a zombie")
    assert [(t.prompt_id, t.prompt, t.text_index) for t in given.tasks()] == [
        ("text-78c9f6ae60a0", "walk like a zombie", 0)] * 2
    assert [t.clip_id for t in given.tasks()] == [TRANSFER[0][2], TRANSFER[2][2]], "the text is not part of the id"
    assert given.texts() == ["walk like a zombie"] and given.sources_without_text() == []


def test_defaults_are_one_seed_base_product_pairing_no_unstylized_slot_and_120_frames():
    plan = AugmentPlan(PROMPTS[:1], STYLES, 1)
    assert len(plan) == 2 and plan.pairing == "product" and plan.shard_size == 64
    assert [t.frames for t in plan.tasks()] == [120, 120] and all(t.style_id for t in plan.tasks())
    assert plan.task(0).seed == stable_int("seed", 0, "000001#0", 0)
    tp = TransferPlan(SOURCES, STYLES, style_keys=["k1", "k2"])
    assert len(tp) == 4 and tp.shard_size == 64, "no unstylized slot unless asked"
    assert [s.cache_key for s in tp.styles] == ["k1", "k2"]
    assert [p.origin for p in plan.prompts] == ["x"], "the plan keeps where each prompt came from"
    assert AugmentPlan(PROMPTS, STYLES, 1, shard_size=1).n_shards == 4


def test_indices_outside_the_plan_are_refused_and_the_edges_are_inside():
    plan = AugmentPlan(PROMPTS, STYLES, 1, shard_size=3)
    assert plan.task(0).index == 0 and plan.task(3).index == 3
    assert plan.shard_range(0) == range(0, 3) and plan.shard_range(1) == range(3, 4)
    for bad in (-1, 4):
        with pytest.raises(IndexError, match=f"clip {bad} outside 0..3"):
            plan.task(bad)
    for bad in (-1, 2):
        with pytest.raises(IndexError, match=f"shard {bad} outside 0..1"):
            plan.shard_range(bad)
    tp = TransferPlan(SOURCES, STYLES)
    assert tp.task(0).index == 0
    for bad in (-1, 4):
        with pytest.raises(IndexError, match=f"clip {bad} outside 0..3"):
            tp.task(bad)


def test_bad_plan_settings_are_refused_naming_them():
    assert len(AugmentPlan(PROMPTS, STYLES, 1)) == 4
    with pytest.raises(ValueError, match="variants: expected >= 1, found 0"):
        AugmentPlan(PROMPTS, STYLES, 0)
    with pytest.raises(ValueError, match="pairing: expected 'product' or 'random', found 'zip'"):
        AugmentPlan(PROMPTS, STYLES, 1, pairing="zip")
    with pytest.raises(ValueError, match="shard_size: expected >= 1, found 0"):
        AugmentPlan(PROMPTS, STYLES, 1, shard_size=0)
    with pytest.raises(ValueError, match="an augment plan needs prompts and styles, found 0 and 2"):
        AugmentPlan([], STYLES, 1)
    with pytest.raises(ValueError, match="a transfer plan needs sources and styles, found 2 and 0"):
        TransferPlan(SOURCES, [])
    with pytest.raises(ValueError, match="1 cache keys for 2 style references"):
        AugmentPlan(PROMPTS, STYLES, 1, style_keys=["k1"])
