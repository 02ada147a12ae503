"""What a resume checks before it trusts an output, message by message: the recorded run (job kind, model and
scorer hashes, inputs), shards outside the plan, error files that cannot be read, shards whose clip ids are
not the plan's, and shards found without a plan.json. Each refusal or redo is what a user reads in the log.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.worker import ShardWorker
from hyperlora_core.shards.read import read_shard
from hyperlora_core.shards.write import build_errors_table, build_shard_table, errors_url, shard_url, write_table_atomic

from .conftest import augment_config, precomputed_settings
from .test_resume import _row_dict

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def written(tmp_path_factory, tiny_corpus):
    """One small augment run written in full (8 clips in shards of 5 and 3, no judges), kept as a template."""
    root = tmp_path_factory.mktemp("resume_checks")
    cfg = augment_config(root, tiny_corpus, scorers="none")  # the judges are not what is checked here
    job = prepare(cfg, log=lambda _: None)
    worker = ShardWorker(job.plan, precomputed_settings(job))
    for k in job.pending:
        worker.run_shard(k)
    return cfg, job


@pytest.fixture
def run(written, tmp_path):
    """A fresh copy of the written run's output, its cache included."""
    cfg, job = written
    out = tmp_path / "out"
    shutil.copytree(cfg.out, out)
    return dataclasses.replace(cfg, out=str(out)), job


def _edit_plan(cfg, change):
    path = Path(cfg.out) / "plan.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _refusal(cfg) -> InputError:
    with pytest.raises(InputError) as err:
        prepare(cfg, log=lambda _: None)
    return err.value


def test_the_written_run_resumes_with_nothing_to_do(run):
    cfg, job = run
    again = prepare(cfg, log=lambda _: None)
    assert again.pending == [] and again.finished == {0, 1} and again.record == job.record


def test_a_plan_of_another_job_kind_is_refused_and_says_so_first(run):
    cfg, _ = run
    _edit_plan(cfg, lambda d: d.update(job="transfer"))
    err = _refusal(cfg)
    assert err.source == f"{cfg.out}/plan.json" and err.problem == "the output already holds a different run"
    assert err.expected == "the same config and models to resume, or a new --out"
    assert err.found == "job: transfer -> augment"


def test_other_model_and_scorer_hashes_are_both_named(run):
    cfg, job = run
    _edit_plan(cfg, lambda d: d.update(model_hash="m0", scorer_hash="s0"))
    assert _refusal(cfg).found == f"model_hash: m0 -> {job.model_hash}; scorer_hash: s0 -> None"


def test_an_older_plan_without_inputs_resumes_and_changed_styles_are_named(run):
    cfg, job = run
    _edit_plan(cfg, lambda d: d.pop("inputs"))
    assert prepare(cfg, log=lambda _: None).pending == []
    _edit_plan(cfg, lambda d: d.update(inputs={**job.record["inputs"], "styles": "0" * 64}))
    assert _refusal(cfg).found == f"styles content (sha256): {'0' * 64} -> {job.record['inputs']['styles']}"


def test_a_shard_outside_the_plan_is_refused_naming_its_index(run):
    cfg, _ = run
    shutil.copy(shard_url(cfg.out, 0), shard_url(cfg.out, 7))
    shutil.copy(shard_url(cfg.out, 0), shard_url(cfg.out, 2))
    err = _refusal(cfg)
    assert str(err) == f"{cfg.out}/shards: shards outside the plan; expected indices < 2; found 2, 7"


def test_an_unreadable_errors_file_gets_its_shard_redone_and_both_files_removed(run):
    cfg, _ = run
    Path(errors_url(cfg.out, 1)).parent.mkdir(exist_ok=True)
    Path(errors_url(cfg.out, 1)).write_bytes(b"PAR1 not really")
    lines: list[str] = []
    again = prepare(cfg, log=lines.append)
    assert again.pending == [1] and again.finished == {0}
    assert lines == ["redoing 1 damaged shards (unreadable, or rows + error rows != planned clips): "
                     "1: unreadable errors file"]
    assert not Path(shard_url(cfg.out, 1)).exists() and not Path(errors_url(cfg.out, 1)).exists()


def _rewrite(cfg, k, rows, errors=None):
    write_table_atomic(build_shard_table(rows), shard_url(cfg.out, k))
    if errors is not None:
        write_table_atomic(build_errors_table(errors), errors_url(cfg.out, k))


def _error_row(row, clip_id):
    return {"clip_id": clip_id, "name": row["name"], "job": "augment", "prompt_id": row["prompt_id"],
            "style_id": row["style_id"], "source_id": None, "variant": row["variant"], "seed": row["seed"],
            "stage": "sample", "error": "boom"}


def test_a_repeated_clip_is_a_damaged_shard_counted_by_rows_and_distinct_ids(run):
    cfg, _ = run
    arrays = read_shard(shard_url(cfg.out, 1))
    rows = [_row_dict(arrays, i) for i in (0, 0, 1)]
    _rewrite(cfg, 1, rows)
    lines: list[str] = []
    assert prepare(cfg, log=lines.append).pending == [1]
    assert lines == ["redoing 1 damaged shards (unreadable, or rows + error rows != planned clips): "
                     "1: clip ids differ from the plan (3 rows, 2 distinct, 3 planned)"]


def test_a_failed_clip_counts_towards_its_shard_only_when_its_id_is_planned(run):
    cfg, _ = run
    arrays = read_shard(shard_url(cfg.out, 1))
    rows = [_row_dict(arrays, i) for i in range(3)]
    _rewrite(cfg, 1, rows[:2], [_error_row(rows[2], rows[2]["clip_id"])])
    kept = prepare(cfg, log=lambda _: None)
    assert kept.pending == [] and kept.finished == {0, 1}  # 2 rows + 1 error row: finished, with a failure
    retried = prepare(dataclasses.replace(cfg, retry_errors=True), log=lambda _: None)
    assert retried.pending == [1] and retried.finished == {0}
    _rewrite(cfg, 1, rows[:2], [_error_row(rows[2], 12345)])
    lines: list[str] = []
    assert prepare(cfg, log=lines.append).pending == [1]
    assert lines == ["redoing 1 damaged shards (unreadable, or rows + error rows != planned clips): "
                     "1: clip ids differ from the plan (e.g. 12345 is not planned in shard 1)"]


def test_without_a_plan_the_first_shard_must_carry_this_runs_model(run):
    cfg, job = run
    (Path(cfg.out) / "plan.json").unlink()
    arrays = read_shard(shard_url(cfg.out, 0))
    _rewrite(cfg, 0, [{**_row_dict(arrays, i), "model_hash": "other"} for i in range(len(arrays.names))])
    err = _refusal(cfg)
    assert err.problem == "the output holds shards of a different run and no plan.json"
    assert err.expected == "the config and models that wrote them, or a new --out"
    assert err.found == f"model_hash: other -> {job.model_hash}"
    assert not (Path(cfg.out) / "plan.json").exists()


@pytest.mark.parametrize("moved_to", [(4, 3), (2, 3)], ids=["beyond", "at_the_shard_count"])
def test_without_a_plan_shards_only_outside_it_are_refused(run, moved_to):
    """The lowest finished shard decides; a shard at exactly the plan's shard count is outside it."""
    cfg, _ = run
    (Path(cfg.out) / "plan.json").unlink()
    shutil.move(shard_url(cfg.out, 0), shard_url(cfg.out, moved_to[0]))
    shutil.move(shard_url(cfg.out, 1), shard_url(cfg.out, moved_to[1]))
    assert _refusal(cfg).found == f"shard {min(moved_to)} is outside this plan's 2 shards"


def test_without_a_plan_other_seeds_and_unknown_clips_are_named_by_the_first_of_each(run):
    cfg, job = run
    (Path(cfg.out) / "plan.json").unlink()
    arrays = read_shard(shard_url(cfg.out, 0))
    rows = [_row_dict(arrays, i) for i in range(len(arrays.names))]
    planned = {t.clip_id: t.seed for t in job.plan.shard_tasks(0)}
    reseeded = [rows[0], {**rows[1], "seed": 111}, {**rows[2], "seed": 222}, *rows[3:]]
    _rewrite(cfg, 0, reseeded)
    assert _refusal(cfg).found == f"seed of clip {rows[1]['clip_id']}: 111 -> {planned[rows[1]['clip_id']]}"
    strangers = [rows[0], {**rows[1], "clip_id": 99001}, {**rows[2], "clip_id": 99002}, *rows[3:]]
    _rewrite(cfg, 0, strangers)
    assert _refusal(cfg).found == ("shard 0 holds 2 clip ids this plan does not (e.g. 99001): other prompts, "
                                   "styles or variants")


def test_an_unreadable_shard_does_not_stop_the_checks_of_the_shards_after_it(run):
    cfg, _ = run
    arrays = read_shard(shard_url(cfg.out, 1))
    _rewrite(cfg, 1, [_row_dict(arrays, i) for i in (0, 0, 1)])
    Path(shard_url(cfg.out, 0)).write_bytes(b"PAR1 not really")
    lines: list[str] = []
    assert prepare(cfg, log=lines.append).pending == [0, 1]
    assert lines == ["redoing 2 damaged shards (unreadable, or rows + error rows != planned clips): "
                     "0: unreadable shard file; 1: clip ids differ from the plan (3 rows, 2 distinct, 3 planned)"]
