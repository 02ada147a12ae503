"""Resume: a rerun trusts only the shards that are this run's and complete, and refuses changed inputs."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.worker import ShardWorker
from hyperlora_core.shards.read import read_shard
from hyperlora_core.shards.write import shard_url

from .conftest import augment_config, precomputed_settings

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _written_run(tmp_path, tiny_corpus):
    """A small augment run prepared, precomputed and written in full: (config, worker settings)."""
    cfg = augment_config(tmp_path, tiny_corpus)
    job = prepare(cfg, log=lambda _: None)
    settings = precomputed_settings(job)
    worker = ShardWorker(job.plan, settings)
    for k in job.pending:
        worker.run_shard(k)
    return cfg, settings


def test_a_resume_redoes_a_damaged_shard_and_trusts_only_shards_that_add_up(tmp_path, tiny_corpus):
    cfg, settings = _written_run(tmp_path, tiny_corpus)
    shard0, shard1 = Path(shard_url(cfg.out, 0)), Path(shard_url(cfg.out, 1))
    good = shard0.read_bytes()
    shard0.write_bytes(good[: len(good) // 2])  # truncated: the name exists, the content does not
    lines: list[str] = []
    again = prepare(cfg, log=lines.append)
    assert again.pending == [0] and again.finished == {1}
    assert any("redoing 1 damaged shards" in line and "0: unreadable shard file" in line for line in lines)
    assert not shard0.exists()  # removed before the rerun, so a killed rerun cannot leave it trusted
    ShardWorker(again.plan, settings).run_shard(0)
    assert shard0.read_bytes() == good
    # a readable shard whose rows do not add up to the plan is redone too
    from hyperlora_core.shards.write import build_shard_table, write_table_atomic

    rows = read_shard(str(shard1))
    assert len(rows) == 3
    write_table_atomic(build_shard_table([]), str(shard1))
    lines.clear()
    assert prepare(cfg, log=lines.append).pending == [1]
    assert any("1: 0 rows + 0 error rows, 3 planned" in line for line in lines)
    # the right number of rows, but not the plan's clips: redone as well
    ShardWorker(again.plan, settings).run_shard(1)
    other = read_shard(str(shard1))
    table = build_shard_table([{**_row_dict(other, i), "clip_id": 7 + i} for i in range(len(other))])
    write_table_atomic(table, str(shard1))
    lines.clear()
    assert prepare(cfg, log=lines.append).pending == [1]
    assert any("1: clip ids differ from the plan (e.g. 7 is not planned in shard 1)" in line for line in lines)


def _row_dict(arrays, i: int) -> dict:
    """Row ``i`` of read-back shard arrays as the writer's row mapping (to write a tampered copy)."""
    row = {"clip_id": int(arrays.clip_id[i]), "name": arrays.names[i], "job": arrays.jobs[i],
           "prompt_id": arrays.prompt_ids[i], "prompt": arrays.prompts[i], "style_id": arrays.style_ids[i],
           "style_label": arrays.style_labels[i], "source_id": arrays.source_ids[i], "variant": int(arrays.variants[i]),
           "seed": int(arrays.seeds[i]), "length": int(arrays.lengths[i]), "fps": float(arrays.fps[i]),
           "style_embedding": arrays.style_embedding[i], "generated_style_embedding": arrays.generated_style_embedding[i],
           "joints": arrays.joints[i], "features": arrays.features[i], "sampler": json.dumps(arrays.sampler[i]),
           "model_hash": arrays.model_hash[i]}
    row.update({m: float(v[i]) for m, v in arrays.metrics.items()})
    return row


def test_a_deleted_plan_is_rebuilt_only_when_the_shards_are_this_runs(tmp_path, tiny_corpus):
    cfg, settings = _written_run(tmp_path, tiny_corpus)
    plan_file = Path(cfg.out) / "plan.json"
    plan_file.unlink()
    with pytest.raises(InputError) as err:
        prepare(dataclasses.replace(cfg, steps=4), log=lambda _: None)  # shards were sampled with 3 steps
    assert "shards of a different run and no plan.json" in str(err.value) and '"steps": 3' in str(err.value)
    with pytest.raises(InputError, match="seed of clip"):
        prepare(dataclasses.replace(cfg, seed=cfg.seed + 1), log=lambda _: None)
    with pytest.raises(InputError, match="clip ids this plan does not"):
        prepare(dataclasses.replace(cfg, styles=1), log=lambda _: None)
    assert not plan_file.exists()
    lines: list[str] = []
    again = prepare(cfg, log=lines.append)
    assert again.pending == [] and plan_file.exists()
    assert any("was missing: rebuilt after checking" in line for line in lines)


def test_a_resume_is_refused_when_the_inputs_content_changed_under_the_same_names(tmp_path, tiny_corpus):
    prompts = tmp_path / "prompts.txt"
    prompts.write_text("a person walks forward\na person waves\n")
    cfg = augment_config(tmp_path, tiny_corpus, prompt_source=str(prompts), prompts=None)
    first = prepare(cfg, log=lambda _: None)
    assert first.record["inputs"]["planned"] == len(first.plan) == 8
    assert prepare(cfg, log=lambda _: None).record["inputs"] == first.record["inputs"]  # unchanged: resumes
    prompts.write_text("a person walks forward\na person jumps\n")  # same file, same count, other text
    with pytest.raises(InputError) as err:
        prepare(cfg, log=lambda _: None)
    assert "prompts content (sha256)" in str(err.value) and "planned clips" not in str(err.value)
    prompts.write_text("a person walks forward\na person waves\na person sits\n")
    with pytest.raises(InputError, match="planned clips: 8 -> 12"):
        prepare(cfg, log=lambda _: None)
