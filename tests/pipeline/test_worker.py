"""A shard end to end without Ray: prepare → precompute → ShardWorker → Parquet, as an actor would run it."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.cache import STYLE
from hyperlora_core.pipeline.config import TransferConfig
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.precompute import UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from hyperlora_core.shards.read import read_shard
from hyperlora_core.shards.write import errors_url, shard_url
from hyperlora_core.pipeline.worker import ShardWorker

from .conftest import augment_config, precomputed_settings

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def augment_run(tmp_path_factory, tiny_corpus):
    tmp = tmp_path_factory.mktemp("aug")
    job = prepare(augment_config(tmp, tiny_corpus), log=lambda _: None)
    settings = precomputed_settings(job)
    worker = ShardWorker(job.plan, settings)
    summaries = [worker.run_shard(k) for k in job.pending]
    return job, settings, worker, summaries


def test_a_shard_holds_every_planned_clip_with_joints_embeddings_and_metrics(augment_run):
    job, settings, _, summaries = augment_run
    assert len(job.plan) == 8 and job.plan.n_shards == 2
    assert [s["rows"] for s in summaries] == [5, 3] and all(s["errors"] == 0 for s in summaries)
    arrays = read_shard(shard_url(settings.out, 0))
    assert [int(i) for i in arrays.clip_id] == [t.clip_id for t in job.plan.shard_tasks(0)]
    for t, joints in zip(job.plan.shard_tasks(0), arrays.joints):
        assert joints.shape == (t.frames, 22, 3) and np.isfinite(joints).all()
    assert np.isfinite(arrays.style_embedding).all() and np.isfinite(arrays.generated_style_embedding).all()
    for name in ("foot_skating_ratio", "style_similarity", "ground_penetration", "mean_jerk"):
        assert np.isfinite(arrays.metrics[name]).all(), name
    sim = arrays.metrics["style_similarity"]
    expect = np.sum(arrays.style_embedding * arrays.generated_style_embedding, 1) / (
        np.linalg.norm(arrays.style_embedding, axis=1) * np.linalg.norm(arrays.generated_style_embedding, axis=1))
    np.testing.assert_allclose(sim, expect, atol=1e-5)
    assert all(f is not None and f.shape == (j.shape[0], 263) for f, j in zip(arrays.features, arrays.joints))


def test_every_clip_is_scored_by_the_shipped_style_classifier_and_text_evaluator(augment_run):
    from hyperlora_core.judges.scorer import SHIPPED_SCORERS, ClipScorer

    job, settings, _, _ = augment_run
    assert job.cfg.scorers == "embedded"
    scorer = ClipScorer.load(SHIPPED_SCORERS)
    assert job.scorer_hash == scorer.content_hash == job.record["scorer_hash"]
    arrays = read_shard(shard_url(settings.out, 0))
    again = scorer.score(arrays.features, arrays.prompts, arrays.style_labels)
    assert arrays.scorer_hash == [scorer.content_hash] * len(arrays)
    assert arrays.style_pred_labels == [r["style_pred_label"] for r in again]
    for key in ("style_pred_prob", "style_ref_prob", "text_match_distance"):
        np.testing.assert_allclose(arrays.scores[key], [r[key] for r in again], atol=1e-4)
    assert np.isfinite(arrays.scores["style_ref_prob"]).all()  # every corpus style is one the classifier knows


def test_scorers_none_leaves_the_columns_null_and_a_bad_scorer_directory_fails_before_work(tmp_path, tiny_corpus):
    from hyperlora_core.errors import InputError

    job = prepare(augment_config(tmp_path / "s", tiny_corpus, prompts=1, styles=1, variants=1, scorers="none"),
                  log=lambda _: None)
    assert job.scorer_hash is None
    settings = precomputed_settings(job)
    ShardWorker(job.plan, settings).run_shard(0)
    arrays = read_shard(shard_url(settings.out, 0))
    assert arrays.style_pred_labels == [None] * len(arrays) and arrays.scorer_hash == [None] * len(arrays)
    assert np.isnan(arrays.scores["text_match_distance"]).all()
    with pytest.raises(InputError, match="not a scorer directory"):
        prepare(augment_config(tmp_path / "bad", tiny_corpus, scorers=str(tmp_path)), log=lambda _: None)
    with pytest.raises(InputError, match="scorer_hash"):  # a rerun with other judges is another run
        prepare(dataclasses.replace(job.cfg, scorers="embedded"), log=lambda _: None)


def test_a_shard_is_byte_identical_when_rerun_and_does_not_depend_on_the_worker(augment_run, tmp_path):
    job, settings, _, _ = augment_run
    other = dataclasses.replace(settings, out=str(tmp_path / "again"))
    ShardWorker(job.plan, other).run_shard(1)
    a, b = read_shard(shard_url(settings.out, 1)), read_shard(shard_url(other.out, 1))
    expected = [t.clip_id for t in job.plan.shard_tasks(1)]
    assert a.clip_id.tolist() == b.clip_id.tolist() == expected  # same rows, same order, none missing
    for x, y in zip(a.joints, b.joints, strict=True):
        assert x.tobytes() == y.tobytes()


def test_a_clip_does_not_depend_on_its_batch(augment_run, tmp_path):
    job, settings, _, _ = augment_run
    single = dataclasses.replace(settings, out=str(tmp_path / "single"), batch_size=1)
    ShardWorker(job.plan, single).run_shard(0)
    a, b = read_shard(shard_url(settings.out, 0)), read_shard(shard_url(single.out, 0))
    assert a.clip_id.tolist() == b.clip_id.tolist() == [t.clip_id for t in job.plan.shard_tasks(0)]
    for x, y in zip(a.joints, b.joints, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-4)


def test_a_bad_clip_is_recorded_and_the_rest_is_written(augment_run, tmp_path):
    job, settings, _, _ = augment_run
    cache = tmp_path / "cache"
    import shutil

    shutil.copytree(settings.cache, cache)
    broken = job.plan.styles[1].cache_key
    (cache / STYLE / f"{broken}.safetensors").write_bytes(b"not a safetensors file")
    bad = dataclasses.replace(settings, out=str(tmp_path / "bad"), cache=str(cache))
    summary = ShardWorker(job.plan, bad).run_shard(0)
    tasks = job.plan.shard_tasks(0)
    failing = [t for t in tasks if t.style == 1]
    assert summary["rows"] == len(tasks) - len(failing) and summary["errors"] == len(failing) > 0
    errs = __import__("pyarrow.parquet", fromlist=["read_table"]).read_table(errors_url(bad.out, 0)).to_pylist()
    assert {e["clip_id"] for e in errs} == {t.clip_id for t in failing}
    assert all(e["stage"] == "input" and broken in e["error"] for e in errs)


def test_a_batch_that_raises_is_retried_clip_by_clip(augment_run, tmp_path, monkeypatch):
    job, settings, _, _ = augment_run
    worker = ShardWorker(job.plan, dataclasses.replace(settings, out=str(tmp_path / "retry")))
    poison = job.plan.task(2).seed
    real = worker._sample

    def flaky(tasks, inputs):  # stands in for a clip whose sampling fails (e.g. out of memory on its length)
        if any(t.seed == poison and t.variant == job.plan.task(2).variant for t in tasks):
            if len(tasks) > 1 or tasks[0].index == 2:
                raise RuntimeError("simulated failure")
        return real(tasks, inputs)

    monkeypatch.setattr(worker, "_sample", flaky)
    summary = worker.run_shard(0)
    assert summary["errors"] == 1 and summary["rows"] == 4


def test_precompute_reuses_what_the_cache_holds(augment_run):
    job, settings, _, _ = augment_run
    chunks = [t for _, t in text_chunks(job.plan.texts(), 256)] + [list(UNCOND_KEY_TEXTS)]
    assert text_task(job.cfg.weights, job.model_hash, chunks, job.cache) == {"computed": 0, "reused": 2}
    refs = [(s.id, s.features) for s in job.styles]
    assert style_task(job.cfg.weights, job.model_hash, refs, settings.sampler, job.cache) == {"computed": 0, "reused": 2}
    other_steps = dataclasses.replace(settings.sampler, steps=4)  # FiLM tables are per sampler timestep
    assert style_task(job.cfg.weights, job.model_hash, refs, other_steps, job.cache) == {"computed": 2, "reused": 0}


def test_prepare_refuses_an_output_holding_a_different_run(augment_run):
    job, _, _, _ = augment_run
    from hyperlora_core.errors import InputError

    changed = dataclasses.replace(job.cfg, variants=3)
    with pytest.raises(InputError) as err:
        prepare(changed, log=lambda _: None)
    assert "variants" in str(err.value) and "plan.json" in str(err.value)
    again = prepare(job.cfg, log=lambda _: None)
    assert again.pending == [] and again.finished == {0, 1}


def test_a_transfer_from_clips_without_captions_says_they_get_the_empty_prompt(tmp_path, tiny_corpus):
    import shutil

    src = tmp_path / "hml"
    shutil.copytree(tiny_corpus / "humanml3d", src, ignore=shutil.ignore_patterns("texts"))
    lines: list[str] = []
    job = prepare(TransferConfig(out=str(tmp_path / "tr"), corpus=str(tiny_corpus), source=str(src),
                                 source_split="test", sources=2, styles=1, steps=3), log=lines.append)
    assert job.record["sources_without_text"] == 2
    assert any("2 of 2 sources have no caption and no --text" in line for line in lines)
    captioned = prepare(TransferConfig(out=str(tmp_path / "tr2"), corpus=str(tiny_corpus), source=str(src),
                                       source_split="test", sources=2, styles=1, steps=3, text="a person walks."),
                        log=lambda _: None)
    assert "sources_without_text" not in captioned.record


def test_transfer_restyles_source_clips(tmp_path, tiny_corpus):
    cfg = TransferConfig(out=str(tmp_path / "tr"), corpus=str(tiny_corpus), sources=2, styles=2, steps=3,
                         batch_size=4, shard_size=4)
    job = prepare(cfg, log=lambda _: None)
    settings = precomputed_settings(job)
    summary = ShardWorker(job.plan, settings).run_shard(0)
    assert summary["rows"] == 4 and summary["errors"] == 0
    arrays = read_shard(shard_url(settings.out, 0))
    assert list(arrays.source_ids) == [s.id for s in job.plan.sources for _ in range(2)]
    assert all(int(s) == -1 for s in arrays.seeds)
    assert [j.shape[0] for j in arrays.joints] == [t.frames for t in job.plan.shard_tasks(0)]


def test_style_selection_unseen_styles_and_text_only(tmp_path, tiny_corpus):
    from hyperlora_core.data import Style100

    unseen = set(Style100(tiny_corpus / "100style").unseen_styles())
    job = prepare(augment_config(tmp_path / "u", tiny_corpus, styles=None, style_labels="unseen", pairing="random"),
                  log=lambda _: None)
    assert {s.label for s in job.styles} == unseen and len(job.plan) == 2 * 2
    named = prepare(augment_config(tmp_path / "n", tiny_corpus, styles=None, style_labels="Zombie, Robot"),
                    log=lambda _: None)
    assert sorted(s.label for s in named.styles) == ["Robot", "Zombie"]
    text_only = prepare(augment_config(tmp_path / "t", tiny_corpus, style_source="none"), log=lambda _: None)
    assert text_only.styles == [] and len(text_only.plan) == 2 * 2
    assert {t.style_id for t in text_only.plan.tasks()} == {None}
    settings = precomputed_settings(text_only)
    summary = ShardWorker(text_only.plan, settings).run_shard(0)
    assert summary["errors"] == 0 and summary["rows"] == 4
    arrays = read_shard(shard_url(settings.out, 0))
    assert np.isnan(arrays.style_embedding).all() and np.isnan(arrays.metrics["style_similarity"]).all()


def test_retry_errors_reruns_only_the_shards_with_failed_clips_and_replaces_their_errors(augment_run, tmp_path,
                                                                                          monkeypatch):
    import shutil

    import hyperlora_core.pipeline.worker as worker_module

    from hyperlora_core.shards.write import errored_shards

    job, settings, _, _ = augment_run
    out = tmp_path / "retry_errors"
    shutil.copytree(settings.out, out)
    cache = tmp_path / "cache2"
    shutil.copytree(settings.cache, cache)
    cfg = dataclasses.replace(job.cfg, out=str(out), cache=str(cache))
    broken = job.plan.styles[1].cache_key
    good = (cache / STYLE / f"{broken}.safetensors").read_bytes()
    (cache / STYLE / f"{broken}.safetensors").write_bytes(b"not a safetensors file")
    (out / "shards" / "shard-000000.parquet").unlink()  # shard 0 is sampled again, with a broken input
    first = prepare(cfg, log=lambda _: None)
    assert first.pending == [0]
    bad = dataclasses.replace(settings, out=str(out), cache=str(cache))
    # The order of the writes is what makes a kill at any point safe (a spy; the real writers run).
    writes: list[str] = []
    real_write, real_remove = worker_module.write_table_atomic, worker_module.remove_file
    monkeypatch.setattr(worker_module, "write_table_atomic",
                        lambda table, url: (writes.append("write " + Path(url).parent.name), real_write(table, url))[1])
    monkeypatch.setattr(worker_module, "remove_file",
                        lambda url: (writes.append("remove " + Path(url).parent.name), real_remove(url))[1])
    ShardWorker(first.plan, bad).run_shard(0)
    # a new shard: its errors first, the shard file last (its presence marks the shard finished)
    assert writes == ["write errors", "write shards"]
    writes.clear()
    assert errored_shards(str(out)) == {0} and prepare(cfg, log=lambda _: None).pending == []  # done, with errors

    (cache / STYLE / f"{broken}.safetensors").write_bytes(good)  # the cause is fixed
    lines = []
    retry = prepare(dataclasses.replace(cfg, retry_errors=True), log=lines.append)
    assert retry.pending == [0] and retry.finished == {1} and any("retrying 1 shards" in x for x in lines)
    summary = ShardWorker(retry.plan, bad).run_shard(0)
    assert summary["errors"] == 0 and summary["rows"] == len(job.plan.shard_tasks(0))
    # a retried shard: the new clip file replaces the old one first, then the stale errors file goes
    assert writes == ["write shards", "remove errors"]
    assert errored_shards(str(out)) == set()  # the stale error rows are gone
    a, b = read_shard(shard_url(settings.out, 0)), read_shard(shard_url(str(out), 0))
    assert a.clip_id.tolist() == b.clip_id.tolist() == [t.clip_id for t in job.plan.shard_tasks(0)]
    for x, y in zip(a.joints, b.joints, strict=True):
        assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize(("changes", "field", "bound"), [
    (dict(steps=100000), "sampler.steps", "1..1000"),
    (dict(steps=50, sampler=SamplerConfig(steps_offset=990)), "sampler.steps_offset", "offset <= 19"),
])
def test_sampler_values_the_schedule_cannot_take_are_refused_before_anything_is_planned(
        tmp_path, tiny_corpus, changes, field, bound):
    cfg = augment_config(tmp_path, tiny_corpus, **changes)
    with pytest.raises(InputError) as err:
        prepare(cfg, log=lambda _: None)
    assert err.value.source == field and bound in str(err.value)
    assert not (Path(cfg.out) / "plan.json").exists()  # a corrected rerun is not pinned to the bad value
    assert not Path(cfg.out).exists()  # nor is an empty output (or its cache folder) left behind


def test_a_rerun_with_other_model_weights_is_refused_naming_the_model_hash(augment_run, tmp_path):
    job, _, _, _ = augment_run
    from hyperlora_core.weights import load_embedded_bundle

    bundle = load_embedded_bundle()
    with torch.no_grad():
        next(bundle.hyperlora.parameters()).add_(1e-3)  # a retrained adapter, same sizes
    bundle.save(tmp_path / "other_weights")
    with pytest.raises(InputError) as err:
        prepare(dataclasses.replace(job.cfg, weights=str(tmp_path / "other_weights")), log=lambda _: None)
    assert "model_hash" in str(err.value) and "plan.json" in str(err.value)


def test_an_actor_asked_for_cuda_without_one_says_so_and_records_the_device_that_ran(augment_run, tmp_path, capsys):
    job, settings, _, _ = augment_run
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the fallback cannot happen here")
    from hyperlora_core.pipeline.job import write_manifest
    from hyperlora_core.pipeline.worker import ShardActor

    moved = dataclasses.replace(settings, out=str(tmp_path / "gpu_run"), device="cuda")
    actor = ShardActor(job.plan, moved)
    assert "requested but torch sees no CUDA device" in capsys.readouterr().out
    summary = actor({"shard": np.array([1])})
    assert summary["device"] == ["cpu"]
    run = dataclasses.replace(job, cfg=dataclasses.replace(job.cfg, out=moved.out))
    manifest = write_manifest(run, [{k: v[0] for k, v in summary.items()}], {"sample_s": 1.0},
                              {"device": "cuda", "actors": 1})
    assert manifest["cluster"]["device"] == "cpu" and manifest["cluster"]["device_requested"] == "cuda"
