"""A job's inputs: prompts, style references and source clips, read from every supported layout and validated."""
from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import numpy as np
import pytest

from hyperlora_core.data.style100 import content_caption
from hyperlora_core.data import ClipRecord, HumanML3D, Style100, write_clip_shard
from hyperlora_core.data.corpus import STYLE_NAMES
from hyperlora_core.data.corpus import write_corpus as real_write_corpus
from hyperlora_core.errors import InputError
from hyperlora_core.motion.skeleton import MAX_FRAMES
from hyperlora_core.pipeline import sources
from hyperlora_core.pipeline.sources import (BadInputsError, Prompt, SourceClip, StyleRef, load_prompts,
                                             load_sources, load_styles, read_source_features)


def feats(frames: int, seed: int = 0, dtype=np.float32) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(frames, 263)).astype(dtype)


def save(path: Path, array: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, array)
    return path


def make_style100(root: Path, clips: dict[str, tuple[str, np.ndarray]]) -> Path:
    """A minimal SMooDi-layout 100STYLE tree: the features and a name dictionary."""
    labels: dict[str, int] = {}
    lines = []
    for clip_id, (style, array) in clips.items():
        save(root / "new_joint_vecs" / f"{clip_id}.npy", array)
        lines.append(f"{clip_id} {style}_FW_00.bvh {labels.setdefault(style, len(labels))}")
    (root / "100STYLE_name_dict_Filter.txt").write_text("\n".join(lines) + "\n")
    return root


def caption_count(root: Path, ids: list[str]) -> int:
    return sum(len([ln for ln in (root / "texts" / f"{i}.txt").read_text().splitlines() if ln.strip()]) for i in ids)


class Log(list):
    def __call__(self, line: str) -> None:
        self.append(line)


# ---- prompts -------------------------------------------------------------------------------------

def test_prompts_from_humanml3d_one_per_caption(tiny_corpus):
    root = tiny_corpus / "humanml3d"
    prompts = load_prompts(str(root), "test", None, corpus=str(tiny_corpus))
    ids = HumanML3D(root, split="test").ids()
    assert len(prompts) == caption_count(root, ids)
    assert len({p.id for p in prompts}) == len(prompts)
    first = prompts[0]
    entry = HumanML3D(root, split="test").get(ids[0])
    assert first.id == f"{ids[0]}#0" and first.text == entry.captions[0].text
    assert first.frames == min(entry.length, MAX_FRAMES)
    assert first.origin.startswith(str(root / "texts" / f"{ids[0]}.txt"))
    assert [p.id for p in prompts[:3]] == [f"{ids[0]}#{k}" for k in range(3)]  # id order, then caption order


def test_embedded_prompts_are_the_corpus_test_split(tiny_corpus):
    embedded = load_prompts("embedded", None, None, corpus=str(tiny_corpus))
    assert embedded == load_prompts(str(tiny_corpus / "humanml3d"), "test", None, corpus="unused")
    train = load_prompts("embedded", "train", None, corpus=str(tiny_corpus))
    assert len(train) > len(embedded)


def test_prompt_limit_keeps_the_first_n(tiny_corpus):
    every = load_prompts(str(tiny_corpus / "humanml3d"), None, None, corpus=str(tiny_corpus))
    assert load_prompts(str(tiny_corpus / "humanml3d"), None, 5, corpus=str(tiny_corpus)) == every[:5]
    with pytest.raises(InputError, match="limit"):
        load_prompts(str(tiny_corpus / "humanml3d"), None, 0, corpus=str(tiny_corpus))


def test_prompts_from_a_text_file(tmp_path):
    path = tmp_path / "prompts.txt"
    path.write_bytes("\ufeff# my prompts\na person walks forward.\n\n  \nsomeone waves\t80\r\nhe jumps\t 120 \n"
                     .encode("utf-8"))
    prompts = load_prompts(str(path), None, None, corpus="unused")
    assert prompts == [Prompt("line000002", "a person walks forward.", None, f"{path}:2"),
                       Prompt("line000005", "someone waves", 80, f"{path}:5"),
                       Prompt("line000006", "he jumps", 120, f"{path}:6")]
    assert load_prompts(str(path), None, 2, corpus="unused") == prompts[:2]


def test_prompts_from_a_url(tmp_path):
    url = f"memory://prompts-{uuid.uuid4().hex}/p.txt"
    import fsspec

    with fsspec.open(url, "w") as f:
        f.write("a person runs\t60\n")
    assert load_prompts(url, None, None, corpus="unused") == [Prompt("line000001", "a person runs", 60, f"{url}:1")]


@pytest.mark.parametrize("content, line, problem", [
    ("ok prompt\nwalks\tfast\n", "line 2", "bad frames suffix"),
    ("walks\t500\n", "line 1", "bad frames suffix"),
    ("walks\n\t100\n", "line 2", "empty prompt"),
])
def test_bad_prompt_lines_name_file_and_line(tmp_path, content, line, problem):
    path = tmp_path / "p.txt"
    path.write_text(content)
    with pytest.raises(InputError, match=problem) as err:
        load_prompts(str(path), None, None, corpus="unused")
    assert err.value.source == str(path) and err.value.field == line


def test_prompt_file_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "p.txt"
    path.write_bytes(b"fine\nstill fine\ncaf\xe9\n")
    with pytest.raises(InputError, match="not UTF-8") as err:
        load_prompts(str(path), None, None, corpus="unused")
    assert err.value.source == str(path) and err.value.field == "line 3"


def test_empty_and_missing_prompt_sources(tmp_path, tiny_corpus):
    empty = tmp_path / "empty.txt"
    empty.write_text("# only a comment\n\n")
    with pytest.raises(InputError, match="no prompts") as err:
        load_prompts(str(empty), None, None, corpus="unused")
    assert err.value.source == str(empty)
    with pytest.raises(InputError, match="missing prompt source") as err:
        load_prompts(str(tmp_path / "nope.txt"), None, None, corpus="unused")
    assert str(tmp_path / "nope.txt") in str(err.value)
    with pytest.raises(InputError, match="no splits"):
        load_prompts(str(tiny_corpus / "humanml3d" / "test.txt"), "test", None, corpus="unused")
    with pytest.raises(InputError, match="nosuch.txt"):
        load_prompts(str(tiny_corpus / "humanml3d"), "nosuch", None, corpus="unused")


def test_zero_prompts_after_the_split_names_path_and_split(tmp_path):
    root = tmp_path / "hml"
    save(root / "new_joint_vecs" / "000001.npy", feats(60))  # no caption file: no prompt
    (root / "test.txt").write_text("000001\n000002\n")
    with pytest.raises(InputError, match="no prompts") as err:
        load_prompts(str(root), "test", None, corpus="unused", log=Log())
    assert err.value.source == f"{root} (split test)"


def test_embedded_writes_the_corpus_when_missing(tmp_path, monkeypatch):
    # The real default corpus takes a while; a small one shows the same behaviour.
    calls = []

    def small_corpus(out):
        calls.append(out)
        return real_write_corpus(out, n_clips=12, n_style_clips=len(STYLE_NAMES), workers=1)

    monkeypatch.setattr(sources, "write_corpus", small_corpus)
    log = Log()
    corpus = tmp_path / "corpus"
    prompts = load_prompts("embedded", "all", None, corpus=str(corpus), log=log)
    assert calls == [corpus] and prompts and any("writing the embedded corpus" in line for line in log)
    styles, _ = load_styles("embedded", None, None, corpus=str(corpus), log=log)
    assert len(calls) == 1 and len(styles) == len(STYLE_NAMES)  # already there: not written again


# ---- styles --------------------------------------------------------------------------------------

def test_styles_from_100style_one_per_style_in_dataset_order(tiny_corpus):
    root = tiny_corpus / "100style"
    refs, bad = load_styles(str(root), None, None, corpus="unused")
    ds = Style100(root)
    assert bad == [] and [r.label for r in refs] == ds.styles() and len(refs) == len(STYLE_NAMES)
    for ref in refs[:3]:
        assert ref.id == ds.ids_for_style(ref.label)[0]
        assert ref.features.dtype == np.float32 and ref.features.shape == (MAX_FRAMES, 263)  # clips are longer
        np.testing.assert_array_equal(ref.features, ds.get(ref.id).features[:MAX_FRAMES])
        assert ref.origin == str(ds.feature_path(ref.id))
        assert not ref.features.flags.writeable
        assert ref.caption == content_caption(ds.info(ref.id).content)  # what a reference fit may condition on
    assert load_styles("embedded", None, None, corpus=str(tiny_corpus))[0][0].id == refs[0].id


def test_style_limit_keeps_the_first_m(tiny_corpus):
    refs, _ = load_styles(str(tiny_corpus / "100style"), None, 3, corpus="unused")
    assert [r.label for r in refs] == Style100(tiny_corpus / "100style").styles()[:3]


def test_bad_style_references_are_listed_together(tmp_path):
    nan = feats(80, 1)
    nan[5, 7] = np.nan
    root = make_style100(tmp_path / "style", {"010000": ("Alpha", feats(80)), "020000": ("Beta", nan),
                                              "030000": ("Gamma", feats(12, 2))})
    with pytest.raises(BadInputsError) as err:
        load_styles(str(root), None, None, corpus="unused", min_frames=40)
    message = str(err.value)
    assert isinstance(err.value, InputError) and len(err.value.errors) == 2
    assert "020000.npy" in message and "non-finite" in message
    assert "030000.npy" in message and "too few frames" in message and "at least 40 frames" in message
    refs, bad = load_styles(str(root), None, None, corpus="unused", min_frames=40, skip_bad=True)
    assert [r.id for r in refs] == ["010000"] and len(bad) == 2
    assert {Path(e.source).name for e in bad} == {"020000.npy", "030000.npy"}


def test_only_bad_style_references_is_an_error_even_when_skipping(tmp_path):
    root = make_style100(tmp_path / "style", {"010000": ("Alpha", feats(10))})
    with pytest.raises(InputError, match="no usable style references"):
        load_styles(str(root), None, None, corpus="unused", skip_bad=True)


def test_styles_from_a_clip_folder_one_per_clip(tmp_path):
    folder = tmp_path / "refs"
    save(folder / "zombie walk.npy", feats(250, 1, np.float64))
    save(folder / "robot.npy", feats(60, 2))
    refs, bad = load_styles(str(folder), None, None, corpus="unused")
    assert bad == [] and [r.id for r in refs] == ["robot", "zombie_walk"] and refs[0].label is None
    assert refs[1].features.shape == (MAX_FRAMES, 263) and refs[1].features.dtype == np.float32
    with pytest.raises(InputError, match="no splits"):
        load_styles(str(folder), "test", None, corpus="unused")


def test_styles_from_parquet_take_the_style_column_as_label(tmp_path):
    shard = str(tmp_path / "shards" / "shard-00000.parquet")
    write_clip_shard([ClipRecord("a", feats(50), None, "x", {"style": "Zombie"}),
                      ClipRecord("b", feats(50, 1), None, "x", {})], shard)
    refs, _ = load_styles(str(tmp_path / "shards"), None, None, corpus="unused")
    assert [(r.id, r.label) for r in refs] == [("a", "Zombie"), ("b", None)]


def test_bad_clips_in_a_folder_are_listed(tmp_path):
    folder = tmp_path / "refs"
    save(folder / "good.npy", feats(60))
    nan = feats(60)
    nan[0, 0] = np.inf
    save(folder / "inf.npy", nan)
    save(folder / "short.npy", feats(10))
    save(folder / "flat.npy", np.zeros((60, 10), np.float32))
    with pytest.raises(BadInputsError) as err:
        load_styles(str(folder), None, None, corpus="unused")
    assert len(err.value.errors) == 3
    for name in ("inf.npy", "short.npy", "flat.npy"):
        assert name in str(err.value)


def test_missing_and_empty_style_sources(tmp_path):
    with pytest.raises(InputError) as err:
        load_styles(str(tmp_path / "nowhere"), None, None, corpus="unused")
    assert str(tmp_path / "nowhere") in str(err.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no clips"):
        load_styles(str(tmp_path / "empty"), None, None, corpus="unused")


# ---- sources -------------------------------------------------------------------------------------

def test_sources_from_humanml3d_one_per_file(tiny_corpus):
    root = tiny_corpus / "humanml3d"
    clips, bad = load_sources(str(root), "test", None, corpus="unused")
    ds = HumanML3D(root, split="test")
    assert bad == [] and [c.id for c in clips] == ds.ids()
    first = ds.get(clips[0].id)
    assert clips[0].caption == first.captions[0].text
    assert clips[0].frames == min(first.length, MAX_FRAMES)
    assert clips[0].locator == f"npy:{root / 'new_joint_vecs' / clips[0].id}.npy"
    np.testing.assert_array_equal(read_source_features(clips[0].locator), first.features[:MAX_FRAMES])
    assert load_sources("embedded", None, None, corpus=str(tiny_corpus))[0] == clips


def test_sources_from_an_npy_folder(tmp_path, synthetic_joints):
    folder = tmp_path / "lib"
    long = save(folder / "long.npy", feats(250, 3, np.float64))
    save(folder / "walk.npy", synthetic_joints(0, frames=81))
    clips, bad = load_sources(str(folder), None, None, corpus="unused")
    assert bad == [] and clips == [SourceClip("long", None, MAX_FRAMES, f"npy:{long}"),
                                   SourceClip("walk", None, 80, f"npy:{folder / 'walk.npy'}")]
    got = read_source_features(clips[0].locator)
    assert got.dtype == np.float32 and got.shape == (MAX_FRAMES, 263)
    np.testing.assert_array_equal(got, np.load(long)[:MAX_FRAMES].astype(np.float32))
    assert read_source_features(clips[1].locator).shape == (80, 263)  # joints come back as features
    assert len(load_sources(str(folder), None, 1, corpus="unused")[0]) == 1


def test_sources_from_parquet_shards_read_back_by_row(tmp_path):
    shard = str(tmp_path / "shard-00000.parquet")
    arrays = [feats(50 + 10 * k, k) for k in range(3)]
    write_clip_shard([ClipRecord(f"clip{k}", a, None, "x", {"prompt": f"prompt {k}"}) for k, a in enumerate(arrays)],
                     shard)
    clips, _ = load_sources(str(tmp_path), None, None, corpus="unused")
    assert [(c.id, c.caption, c.frames) for c in clips] == [(f"clip{k}", f"prompt {k}", 50 + 10 * k) for k in range(3)]
    assert clips[2].locator == f"parquet:{shard}::2"
    for clip, array in zip(clips, arrays, strict=True):
        np.testing.assert_array_equal(read_source_features(clip.locator), array)


def test_sources_from_a_url(tmp_path):
    url = f"memory://lib-{uuid.uuid4().hex}"
    write_clip_shard([ClipRecord("a", feats(45), None, "x", {})], f"{url}/shard-00000.parquet")
    clips, _ = load_sources(url, None, None, corpus="unused")
    assert clips[0].locator.startswith("parquet:memory://") and clips[0].locator.endswith("::0")
    np.testing.assert_array_equal(read_source_features(clips[0].locator), feats(45))


def test_duplicate_ids_name_both_origins(tmp_path):
    folder = tmp_path / "lib"
    save(folder / "a b.npy", feats(60))
    save(folder / "a_b.npy", feats(60, 1))
    with pytest.raises(BadInputsError, match="duplicate") as err:
        load_sources(str(folder), None, None, corpus="unused")
    assert "a b.npy" in str(err.value) and "a_b.npy" in str(err.value)
    clips, bad = load_sources(str(folder), None, None, corpus="unused", skip_bad=True)
    assert [c.id for c in clips] == ["a_b"] and len(bad) == 1


def test_bad_sources_are_collected_like_styles(tmp_path):
    root = tmp_path / "hml"
    save(root / "new_joint_vecs" / "000001.npy", feats(60))
    save(root / "new_joint_vecs" / "000002.npy", feats(20))
    with pytest.raises(BadInputsError, match="000002.npy"):
        load_sources(str(root), None, None, corpus="unused")
    clips, bad = load_sources(str(root), None, None, corpus="unused", skip_bad=True)
    assert [c.id for c in clips] == ["000001"] and clips[0].caption is None and len(bad) == 1


def test_bad_locators_and_vanished_files(tmp_path):
    for locator in ("nonsense", "zip:/x.npy", "parquet:/x.parquet", "parquet:/x.parquet::two"):
        with pytest.raises(InputError, match="bad source locator"):
            read_source_features(locator)
    with pytest.raises(InputError, match="missing file"):
        read_source_features(f"npy:{tmp_path / 'gone.npy'}")
    shard = str(tmp_path / "s.parquet")
    write_clip_shard([ClipRecord("a", feats(45), None, "x", {})], shard)
    with pytest.raises(InputError, match="no such row"):
        read_source_features(f"parquet:{shard}::1")


def test_missing_and_empty_source_libraries(tmp_path, tiny_corpus):
    with pytest.raises(InputError, match="missing file"):
        load_sources(str(tmp_path / "nowhere"), None, None, corpus="unused")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no clips found"):
        load_sources(str(tmp_path / "empty"), None, None, corpus="unused")
    with pytest.raises(InputError, match="missing split file"):
        load_sources(str(tiny_corpus / "humanml3d"), "nosuch", None, corpus="unused")


# ---- conformance with the real datasets ------------------------------------------------------------

def test_real_100style_references(fixtures_dir):
    log = Log()
    refs, bad = load_styles(str(fixtures_dir / "100style"), None, None, corpus="unused", log=log)
    # Only two of the 47 filtered styles have a file here: the rest are reported, never fatal.
    assert bad == [] and [(r.id, r.label) for r in refs] == [("030031", "Aeroplane"), ("031231", "Chicken")]
    for ref in refs:
        raw = np.load(fixtures_dir / "100style" / "new_joint_vecs" / f"{ref.id}.npy")
        assert raw.dtype == np.float64 and len(raw) > MAX_FRAMES
        assert ref.features.dtype == np.float32 and ref.features.shape == (MAX_FRAMES, 263)
        np.testing.assert_allclose(ref.features, raw[:MAX_FRAMES], rtol=1e-6, atol=1e-6)
    assert any("have no clip on disk" in line for line in log) and any("have no file" in line for line in log)


def test_real_humanml3d_sources_and_prompts(fixtures_dir, tmp_path):
    root = fixtures_dir / "humanml3d"
    clips, _ = load_sources(str(root), None, None, corpus="unused")
    raw = np.load(root / "new_joint_vecs" / "012314.npy")
    assert [(c.id, c.frames) for c in clips] == [("012314", len(raw))]
    np.testing.assert_array_equal(read_source_features(clips[0].locator), raw)
    # 012314 is not in the official test split (4,384 ids, all others absent here): nothing to restyle.
    log = Log()
    with pytest.raises(InputError, match="no usable source clips") as err:
        load_sources(str(root), "test", None, corpus="unused", log=log)
    assert "split test" in str(err.value) and any("4384 listed ids have no file" in line for line in log)
    # The caption file shipped here belongs to another clip; give it to this one to read real captions.
    copy = tmp_path / "hml"
    shutil.copytree(root, copy, copy_function=shutil.copyfile)
    os.replace(copy / "texts" / "000000.txt", copy / "texts" / "012314.txt")
    prompts = load_prompts(str(copy), None, None, corpus="unused")
    assert [p.id for p in prompts] == [f"012314#{k}" for k in range(4)]
    assert prompts[0].text == "a man kicks something or someone with his left leg."
    assert {p.frames for p in prompts} == {len(raw)}
    assert load_sources(str(copy), None, None, corpus="unused")[0][0].caption == prompts[0].text


def test_loaded_items_are_the_documented_types(tiny_corpus):
    prompts = load_prompts("embedded", None, 2, corpus=str(tiny_corpus))
    refs, _ = load_styles("embedded", None, 2, corpus=str(tiny_corpus))
    clips, _ = load_sources("embedded", None, 2, corpus=str(tiny_corpus))
    assert all(isinstance(p, Prompt) for p in prompts) and all(isinstance(r, StyleRef) for r in refs)
    assert all(isinstance(c, SourceClip) for c in clips)


def test_an_unwritable_corpus_folder_is_one_clear_error(tmp_path):
    from hyperlora_core.pipeline.sources import ensure_corpus

    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError) as err:
        ensure_corpus(tmp_path / "afile" / "corpus", "humanml3d", log=lambda _: None)
    assert err.value.source == str(tmp_path / "afile" / "corpus") and err.value.problem == "output not writable"
