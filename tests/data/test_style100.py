"""100STYLE reader (SMooDi layout): labels, content codes, missing ids, and cutting long references."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hyperlora_core.data import Style100, StyleClip, crop, random_crop, windows
from hyperlora_core.data.style100 import parse_bvh_name
from hyperlora_core.errors import InputError


@pytest.fixture
def style_copy(style_fixture, build, tmp_path):
    """A writable copy of the real 100STYLE fixture."""
    return build.copy_tree(style_fixture, tmp_path / "100style")


def _tiny(root, build, rows, files):
    """A minimal SMooDi tree: a name dictionary with ``rows`` and feature files for ``files``."""
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "100STYLE_name_dict.txt").write_text("\n".join(rows) + "\n")
    for i, (clip_id, frames) in enumerate(files.items()):
        np.save(root / "new_joint_vecs" / f"{clip_id}.npy", build.features(frames, seed=i, dtype=np.float64))
    return root


# ---- real data -------------------------------------------------------------------------------
def test_loads_the_two_real_clips_and_casts_them_to_float32(style_fixture):
    data = Style100(style_fixture)
    assert data.ids() == ["030031", "031231"] and len(data) == 2
    clips = list(data)
    assert [(c.id, c.style, c.label, c.content, c.length) for c in clips] == [
        ("030031", "Aeroplane", 0, "FW", 352), ("031231", "Chicken", 4, "FW", 379)]
    raw = np.load(style_fixture / "new_joint_vecs" / "030031.npy")
    assert raw.dtype == np.float64 and clips[0].features.dtype == np.float32
    np.testing.assert_allclose(clips[0].features, raw, rtol=1e-6, atol=1e-7)
    assert data.report.loaded == 2 and data.report.skipped == []


def test_ids_listed_without_a_file_are_reported_missing_in_one_line(style_fixture):
    report = Style100(style_fixture).scan()
    assert len(report.missing) == 7518 and "030031" not in report.missing and "M030031" in report.missing
    missing_lines = [line for line in report.summary().splitlines() if line.startswith("missing")]
    assert missing_lines == ["missing: 7518 listed but without a file (e.g. 030001, M030001, 030002, M030002, "
                             "030003, ...)"]


def test_strict_mode_stops_at_the_first_missing_file(style_fixture):
    with pytest.raises(InputError, match=r"new_joint_vecs/030001.npy: missing file; field id 030001"):
        Style100(style_fixture, strict=True)


def test_style_labels_and_content_codes_come_from_the_indexes(style_fixture):
    data = Style100(style_fixture)
    assert len(data.styles()) == 47 and data.styles()[:2] == ["Aeroplane", "Angry"]
    assert data.labels()["Chicken"] == 4 and data.labels()["Zombie"] == 46
    assert data.ids_for_style("Chicken") == ["031231"]
    assert len(data.ids_for_style("Chicken", include_missing=True)) == 160
    assert data.ids_for_content("FW") == ["030031", "031231"]
    assert set(data.ids_for_content("TR1", include_missing=True)) and data.ids_for_content("TR1") == []
    mirrored = data.info("M031231")
    assert mirrored.mirrored and (mirrored.style, mirrored.label, mirrored.bvh) == ("Chicken", 4, "Chicken_FW_00.bvh")
    with pytest.raises(KeyError, match="unknown style 'Ballet'"):
        data.ids_for_style("Ballet")


def test_the_corrupted_bvh_name_in_the_released_dictionary_is_read_from_its_prefix(style_fixture):
    data = Style100(style_fixture)
    info = data.info("037974")
    assert (info.style, info.content, info.label) == ("Zombie", "BR", 46)
    assert any("Zombie_BR_03.b037912vh" in note for note in data.report.notes)
    assert data.report.skipped == []
    assert parse_bvh_name("Aeroplane_BR_00.bvh") == ("Aeroplane", "BR", 0)
    assert parse_bvh_name("Drunk_TR1_12.bvh") == ("Drunk", "TR1", 12)
    assert parse_bvh_name("no_style.bvh") is None


def test_unseen_styles_file_is_optional(style_copy):
    assert Style100(style_copy).unseen_styles() == []
    (style_copy / "unseen_styles.txt").write_text("# held out\nChicken\nAeroplane  # also\nBallet\n\n")
    data = Style100(style_copy)
    assert data.unseen_styles() == ["Chicken", "Aeroplane"]
    assert "unseen_styles.txt: unknown style; field line 4" in data.report.details()[0]


def test_unknown_unseen_styles_raise_in_strict_mode(tmp_path, build):
    root = _tiny(tmp_path, build, ["000001 Cat_FW_00.bvh 3"], {"000001": 60})
    (root / "unseen_styles.txt").write_text("Cat\nBallet\n")
    with pytest.raises(InputError, match="unseen_styles.txt: unknown style; field line 2.*found 'Ballet'"):
        Style100(root, strict=True).unseen_styles()


def test_splits_from_splits_json_or_split_files(style_copy):
    (style_copy / "splits.json").write_text(json.dumps({"train": ["030031", "030001"], "test": ["031231"]}))
    train = Style100(style_copy, split="train")
    assert train.ids() == ["030031"] and train.report.missing == ["030001"]
    assert Style100(style_copy, split="test").ids() == ["031231"]
    (style_copy / "val.txt").write_text("031231\n")
    assert Style100(style_copy, split="val").ids() == ["031231"]
    with pytest.raises(InputError, match="nosuch.txt: missing split file"):
        Style100(style_copy, split="nosuch")


# ---- bad input ------------------------------------------------------------------------------
def test_bad_files_are_skipped_and_good_ones_kept(tmp_path, build):
    root = _tiny(tmp_path, build, ["000001 Cat_FW_00.bvh 3", "000002 Cat_FW_01.bvh 3", "000003 Cat_BR_00.bvh 3"],
                 {"000001": 250, "000002": 250, "000003": 20})
    bad = build.features(250, dtype=np.float64)
    bad[100, 7] = np.inf
    np.save(root / "new_joint_vecs" / "000002.npy", bad)
    data = Style100(root)
    assert [c.id for c in data] == ["000001"]
    details = data.report.details()
    assert "000002.npy: non-finite values" in details[0] and "first in frame 100" in details[0]
    assert "000003.npy: too few frames" in details[1]
    assert data.styles() == ["Cat"] and data.labels() == {"Cat": 3}
    with pytest.raises(InputError, match="000002.npy: non-finite values"):
        data.get("000002")


def test_malformed_name_dictionary_lines_name_their_line(tmp_path, build):
    root = _tiny(tmp_path, build, ["000001 Cat_FW_00.bvh 3", "000002 Cat_FW_01.bvh", "000003 x.bvh 3"],
                 {"000001": 60})
    data = Style100(root)
    assert data.ids() == ["000001"]
    details = data.report.details()
    assert "100STYLE_name_dict.txt: malformed index line; field line 2" in details[0]
    assert "field line 3" in details[1] and "'000003 x.bvh 3'" in details[1]
    with pytest.raises(InputError, match="name_dict.txt: malformed index line; field line 2"):
        Style100(root, strict=True)


def test_a_style_json_alone_is_enough_and_a_folder_without_index_is_refused(tmp_path, build):
    (tmp_path / "a" / "new_joint_vecs").mkdir(parents=True)
    with pytest.raises(InputError, match="not a 100STYLE directory; expected a 100STYLE_name_dict"):
        Style100(tmp_path / "a")
    np.save(tmp_path / "a" / "new_joint_vecs" / "000001.npy", build.features(60))
    (tmp_path / "a" / "my_style.json").write_text(json.dumps({"Robot": ["000001", "M000001"], "Old": []}))
    data = Style100(tmp_path / "a")
    assert data.ids() == ["000001"] and data.labels() == {"Old": 0, "Robot": 1}
    assert data.report.missing == ["M000001"] and data.info("000001").content is None
    (tmp_path / "a" / "broken_style.json").write_text("[1, 2]")
    assert "broken_style.json: malformed JSON index" in Style100(tmp_path / "a").report.details()[0]


# ---- cutting long references ---------------------------------------------------------------
def test_windows_cover_the_clip_and_end_aligned():
    clip = np.arange(352)[:, None] * np.ones((1, 263))
    starts = [int(w[0, 0]) for w in windows(clip)]
    assert starts == [0, 156] and all(len(w) == 196 for w in windows(clip))
    assert [int(w[0, 0]) for w in windows(clip, 196, stride=100)] == [0, 100, 156]
    assert [int(w[0, 0]) for w in windows(clip, 176, stride=176)] == [0, 176]
    short = clip[:100]
    assert len(windows(short)) == 1 and windows(short)[0] is short


def test_windows_and_crops_of_a_style_clip_keep_its_labels(style_fixture):
    clip = Style100(style_fixture).get("031231")
    parts = windows(clip, 196, stride=96)
    assert [p.start_frame for p in parts] == [0, 96, 183]
    assert all(isinstance(p, StyleClip) and p.style == "Chicken" and p.length == 196 for p in parts)
    cut = crop(clip, 196, offset=50)
    np.testing.assert_array_equal(cut.features, clip.features[50:246])
    assert cut.start_frame == 50 and crop(cut, 100, 10).start_frame == 60


def test_crops_are_deterministic_and_random_crops_need_a_generator():
    clip = np.arange(300)[:, None] * np.ones((1, 263))
    np.testing.assert_array_equal(crop(clip, 196), clip[:196])
    with pytest.raises(ValueError, match=r"offset must be in \[0, 104\]"):
        crop(clip, 196, offset=105)
    a = random_crop(clip, 196, np.random.default_rng(7))
    b = random_crop(clip, 196, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert len(a) == 196
    with pytest.raises(TypeError, match="numpy Generator"):
        random_crop(clip, 196, 7)
    assert len(random_crop(clip[:50], 196, np.random.default_rng(0))) == 50
