"""The job's bookkeeping around the plan: manifest.json as written (every count, rate and field), the config as
Ray processes see it, the code version, the style labels a source resolves to, and rows counted from footers."""
from __future__ import annotations

import dataclasses
import json
import platform
import re
import shutil
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hyperlora_core.data import Style100
from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.errors import InputError
from hyperlora_core.models.config import DiffusionConfig
from hyperlora_core.pipeline.config import TransferConfig, identity_diff
from hyperlora_core.pipeline.job import (REPO, check_sampler_fits_schedule, code_version, count_rows, for_cluster,
                                         prepare, style_labels, write_manifest)
from hyperlora_core.pipeline.sources import load_prompts
from hyperlora_core.shards.write import shard_url
from hyperlora_core.pipeline.worker import ShardWorker
from schemas.clip_shard import CLIP_SHARD_VERSION
from schemas.manifest import MANIFEST_VERSION

from .conftest import augment_config, precomputed_settings

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def half_written(tmp_path_factory, tiny_corpus):
    """An 8-clip augment run (shards of 5 and 3) whose first shard was written by an earlier run and whose
    second this run wrote: the manifest must tell the two apart."""
    root = tmp_path_factory.mktemp("manifest")
    cfg = augment_config(root, tiny_corpus, scorers="none")
    first = prepare(cfg, log=lambda _: None)
    worker = ShardWorker(first.plan, precomputed_settings(first))
    worker.run_shard(0)
    job = prepare(cfg, log=lambda _: None)
    assert job.pending == [1] and job.finished == {0}
    summary = ShardWorker(job.plan, precomputed_settings(job)).run_shard(1)
    return job, summary


def test_the_manifest_records_the_whole_output_and_this_run_apart(half_written):
    job, summary = half_written
    summary = {**summary, "seconds": 0.7, "device": "cpu"}
    doc = write_manifest(job, [summary], {"plan_s": 0.12345, "sample_s": 0.7}, {"device": "cpu", "actors": 1})
    assert json.loads((Path(job.cfg.out) / "manifest.json").read_text()) == doc
    assert doc["schema_version"] == MANIFEST_VERSION and doc["clip_shard_version"] == CLIP_SHARD_VERSION
    assert doc["job"] == "augment" and doc["config"] == job.cfg.to_dict()
    assert (doc["model_hash"], doc["scorer_hash"]) == (job.model_hash, None)
    assert doc["code_version"] == code_version() and doc["python"] == platform.python_version()
    assert doc["counts"] == {"planned": 8, "written": 8, "errors": 0, "shards": 2, "shards_skipped": 1,
                             "shards_run": 1, "clips_this_run": 3, "skipped_inputs": 0}
    assert doc["timings"] == {"plan_s": 0.123, "sample_s": 0.7}
    assert doc["clips_per_s"] == round(3 / 0.7, 3) == 4.286 and doc["clips_per_actor_s"] == 4.286
    assert doc["cluster"] == {"device": "cpu", "actors": 1, "device_requested": "cpu"}
    assert doc["shards_this_run"] == [summary] and doc["skipped_inputs"] == []
    assert set(doc) == {"schema_version", "clip_shard_version", "job", "config", "model_hash", "scorer_hash",
                        "code_version", "python", "counts", "timings", "clips_per_s", "clips_per_actor_s",
                        "cluster", "shards_this_run", "skipped_inputs"}


def test_a_run_that_sampled_nothing_has_no_rates_and_names_the_devices_that_ran(half_written):
    job, summary = half_written
    doc = write_manifest(job, [], {"sample_s": 0.0}, {"device": "auto"})
    assert doc["clips_per_s"] is None and doc["clips_per_actor_s"] is None
    assert doc["cluster"]["device"] == "auto" and doc["counts"]["clips_this_run"] == 0
    two = [{**summary, "seconds": 1.0, "device": "cuda:0"}, {**summary, "seconds": 1.0, "device": "cpu"}]
    doc = write_manifest(job, two, {"sample_s": 2.0}, {"device": "auto"})
    assert doc["cluster"]["device"] == "cpu+cuda:0" and doc["cluster"]["device_requested"] == "auto"
    assert doc["clips_per_actor_s"] == 3.0 and doc["counts"]["shards_run"] == 2


def test_rows_are_counted_from_every_shard_file_and_a_missing_folder_has_none(half_written, tmp_path):
    job, _ = half_written
    assert count_rows(f"{job.cfg.out}/shards") == 8
    assert count_rows(str(tmp_path / "absent")) == 0


def test_ray_processes_get_absolute_paths_and_never_memory_urls(tmp_path, monkeypatch, tiny_corpus):
    monkeypatch.chdir(tmp_path)
    cfg = augment_config(tmp_path, tiny_corpus).replace(out="rel/out", weights="embedded", scorers="s3://b/scorers")
    seen = for_cluster(cfg)
    assert seen.out == str(tmp_path / "rel" / "out") and seen.weights == "embedded"
    assert seen.scorers == "s3://b/scorers" and seen.corpus == str(tiny_corpus)
    already = for_cluster(seen)
    assert already == seen
    with pytest.raises(InputError) as err:
        for_cluster(cfg.replace(out="memory://run"))
    assert err.value.field == "out" and err.value.problem == "memory:// cannot be shared between Ray processes"
    assert err.value.found == "an in-process memory filesystem"


def test_the_code_version_names_the_commit_and_whether_tracked_files_changed():
    git = ["git", "-C", str(REPO)]
    try:
        sha = subprocess.run(git + ["rev-parse", "--short=12", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout: the version has no commit to name")
    dirty = subprocess.run(git + ["status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                           check=True).stdout.strip()
    version = code_version()
    assert re.fullmatch(r"[^+\s]+\+g" + sha + (r"\.dirty" if dirty else ""), version), version


def test_style_labels_resolve_to_named_seen_or_unseen_styles(tiny_corpus, tmp_path):
    cfg = augment_config(tmp_path, tiny_corpus)
    data = Style100(Path(tiny_corpus) / "100style")
    unseen = data.unseen_styles()
    assert unseen, "the embedded corpus lists its held-out styles"
    assert style_labels(cfg.replace(style_labels=None)) is None
    assert style_labels(cfg.replace(style_labels=" Zombie, ,Old ")) == ["Zombie", "Old"]
    assert style_labels(cfg.replace(style_labels="unseen")) == sorted(unseen)
    seen = style_labels(cfg.replace(style_labels="seen"))
    assert seen == [s for s in data.styles() if s not in set(unseen)] and not set(seen) & set(unseen)


def test_style_labels_name_a_source_without_a_100style_folder_or_without_held_out_styles(tiny_corpus, tmp_path):
    cfg = augment_config(tmp_path, tiny_corpus)
    with pytest.raises(InputError) as err:
        style_labels(cfg.replace(style_labels="seen", corpus=str(tmp_path / "nothing")))
    assert err.value.source == str(tmp_path / "nothing" / "100style") and err.value.field == "style_labels"
    assert err.value.found == "seen" and err.value.problem == "no 100STYLE directory for style_labels"
    bare = tmp_path / "bare"
    (bare / "100style").mkdir(parents=True)
    for f in (Path(tiny_corpus) / "100style").iterdir():
        if f.name != "unseen_styles.txt":
            (shutil.copytree if f.is_dir() else shutil.copy)(f, bare / "100style" / f.name)
    with pytest.raises(InputError) as err:
        style_labels(dataclasses.replace(cfg, style_labels="unseen", corpus=str(bare)))
    assert err.value.problem == "no unseen styles listed" and err.value.found == "none"
    assert err.value.expected == "unseen_styles.txt naming the held-out styles"


def test_sampler_settings_the_schedule_cannot_take_are_refused_with_the_limit():
    bundle = SimpleNamespace(config=SimpleNamespace(diffusion=DiffusionConfig()))
    with pytest.raises(InputError) as err:
        check_sampler_fits_schedule(SamplerConfig(steps=1001), bundle, "w")
    assert str(err.value) == ("sampler.steps: more DDIM steps than the model's noise schedule has levels; "
                              "expected 1..1000 (the schedule of w); found 1001")
    check_sampler_fits_schedule(SamplerConfig(steps=50, steps_offset=19), bundle, "w")  # first step 999
    with pytest.raises(InputError) as err:
        check_sampler_fits_schedule(SamplerConfig(steps=50, steps_offset=20), bundle, "w")
    assert str(err.value) == ("sampler.steps_offset: the offset pushes the first DDIM timestep past the last level; "
                              "expected an offset <= 19 for 50 steps over 1000 levels; found 20")


def test_the_prompt_split_decides_which_captions_are_planned(tiny_corpus, tmp_path):
    cfg = augment_config(tmp_path, tiny_corpus, prompt_split="train", prompts=3, scorers="none")
    job = prepare(cfg, log=lambda _: None)
    want = load_prompts("embedded", "train", 3, corpus=str(tiny_corpus), log=lambda _: None)
    test = load_prompts("embedded", "test", 3, corpus=str(tiny_corpus), log=lambda _: None)
    assert [p.id for p in want] != [p.id for p in test]
    assert sorted({t.prompt_id for t in job.plan.tasks()}) == sorted(p.id for p in want)


def test_a_plan_json_without_an_identity_is_a_different_run(half_written):
    job, _ = half_written
    plan = Path(job.cfg.out) / "plan.json"
    saved = plan.read_text()
    try:
        doc = json.loads(saved)
        doc.pop("identity")
        plan.write_text(json.dumps(doc))
        with pytest.raises(InputError) as err:
            prepare(job.cfg, log=lambda _: None)
        assert err.value.problem == "the output already holds a different run"
        assert err.value.found == "; ".join(identity_diff({}, job.cfg.identity()))
        assert err.value.found.split("; ")[0].split(": ", 1)[1].startswith("<absent> -> ")
    finally:
        plan.write_text(saved)


def test_a_transfer_records_its_sources_and_skips_a_bad_one_when_asked(tiny_corpus, tmp_path):
    library = tmp_path / "library"
    library.mkdir()
    rng = np.random.default_rng(0)
    np.save(library / "good.npy", rng.normal(size=(40, 263)).astype(np.float32))
    np.save(library / "short.npy", rng.normal(size=(3, 263)).astype(np.float32))
    cfg = TransferConfig(out=str(tmp_path / "out"), corpus=str(tiny_corpus), source=str(library), styles=1, steps=3,
                         scorers="none", skip_bad_inputs=True)
    job = prepare(cfg, log=lambda _: None)
    assert job.record["sources"] == 1 and job.record["styles"] == 1
    assert len(job.skipped_inputs) == 1 and "short.npy" in job.record["skipped_inputs"][0]
    with pytest.raises(InputError) as err:
        prepare(cfg.replace(out=str(tmp_path / "strict"), skip_bad_inputs=False), log=lambda _: None)
    assert "short.npy" in str(err.value)


def test_a_resume_lists_the_first_five_damaged_shards_and_says_there_are_more(tiny_corpus, tmp_path):
    cfg = augment_config(tmp_path, tiny_corpus, prompts=3, shard_size=1, scorers="none")
    first = prepare(cfg, log=lambda _: None)
    assert first.plan.n_shards == 12
    for k in range(7):
        url = shard_url(cfg.out, k)
        Path(url).parent.mkdir(parents=True, exist_ok=True)
        Path(url).write_bytes(b"not parquet")
    lines: list[str] = []
    job = prepare(cfg, log=lines.append)
    assert job.pending == list(range(12)) and not any(Path(shard_url(cfg.out, k)).exists() for k in range(7))
    (line,) = [x for x in lines if x.startswith("redoing")]
    assert line.startswith("redoing 7 damaged shards (unreadable, or rows + error rows != planned clips): 0: ")
    assert line.endswith(" ...") and [p.split(":")[0] for p in line.split(": ", 1)[1].split("; ")] == \
        ["0", "1", "2", "3", "4"]


def test_a_retry_lists_the_first_ten_shards_with_failed_clips_and_says_there_are_more(tiny_corpus, tmp_path):
    from hyperlora_core.shards.write import build_errors_table, build_shard_table, errors_url, write_table_atomic

    cfg = augment_config(tmp_path, tiny_corpus, prompts=3, shard_size=1, scorers="none")
    first = prepare(cfg, log=lambda _: None)
    assert first.plan.n_shards == 12
    # Shards 0-10 finished with their one clip failed (an empty shard file and one error row), 11 not written.
    for k in range(11):
        (task,) = first.plan.shard_tasks(k)
        write_table_atomic(build_errors_table([{
            "clip_id": task.clip_id, "name": task.name, "job": "augment", "prompt_id": task.prompt_id,
            "style_id": task.style_id, "source_id": None, "variant": task.variant, "seed": task.seed,
            "stage": "sample", "error": "boom"}]), errors_url(cfg.out, k))
        write_table_atomic(build_shard_table([]), shard_url(cfg.out, k))
    assert prepare(cfg, log=lambda _: None).pending == [11]  # finished with failures: not retried unasked
    lines: list[str] = []
    job = prepare(dataclasses.replace(cfg, retry_errors=True), log=lines.append)
    assert job.pending == list(range(12)) and job.finished == set()
    assert [x for x in lines if x.startswith("retrying")] == \
        ["retrying 11 shards with failed clips: 0, 1, 2, 3, 4, 5, 6, 7, 8, 9 ..."]


def test_what_the_prompt_reader_skips_reaches_the_jobs_log(tiny_corpus, tmp_path):
    captions = tmp_path / "humanml3d"
    shutil.copytree(tiny_corpus / "humanml3d", captions)
    first = (captions / "test.txt").read_text().split()[0]
    (captions / "texts" / f"{first}.txt").write_bytes(b"\xff\xfe not a caption")
    cfg = augment_config(tmp_path, tiny_corpus, prompt_source=str(captions), prompt_split="test", prompts=2,
                         scorers="none")
    lines: list[str] = []
    job = prepare(cfg, log=lines.append)
    assert first not in {t.prompt_id.split("#")[0] for t in job.plan.tasks()}
    assert f"prompts from {captions} (split test): 1 files skipped (caption file is not UTF-8: 1); first: " \
           f"{captions}/texts/{first}.txt: caption file is not UTF-8; expected UTF-8 text; found byte 0xff at " \
           "offset 0" in lines
