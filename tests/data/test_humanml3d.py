"""HumanML3D reader: the official layout, caption segments, normalisation, and every way a file can be bad."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hyperlora_core.data import Caption, HumanML3D, base_id, is_mirrored
from hyperlora_core.data.humanml3d import parse_caption_line, segment_name
from hyperlora_core.errors import InputError


@pytest.fixture
def real(hml_fixture, build, tmp_path):
    """The real fixture tree, plus the README's caption file for clip 012314 (the fixture has no texts for it)."""
    root = build.copy_tree(hml_fixture, tmp_path / "hml")
    (root / "texts" / "012314.txt").write_bytes((hml_fixture / "texts" / "000000.txt").read_bytes())
    return root


# ---- real data -------------------------------------------------------------------------------
def test_reads_the_real_clip_with_its_captions_and_joints(real, hml_fixture):
    data = HumanML3D(real, load_joints=True)
    assert data.ids() == ["012314"] and len(data) == 1
    (entry,) = list(data)
    assert (entry.name, entry.clip_id, entry.start_frame) == ("012314", "012314", 0)
    assert entry.features.dtype == np.float32 and entry.features.shape == (170, 263)
    np.testing.assert_array_equal(entry.features, np.load(hml_fixture / "new_joint_vecs" / "012314.npy"))
    assert entry.joints.shape == (170, 22, 3)
    assert entry.source_path.endswith("new_joint_vecs/012314.npy")
    assert len(entry.captions) == 4 and all(c.whole_clip for c in entry.captions)
    first = entry.captions[0]
    assert first.text == "a man kicks something or someone with his left leg."
    assert first.tokens[:3] == ("a/DET", "man/NOUN", "kick/VERB") and len(first.tokens) == 10
    assert data.report.ok and data.report.loaded == 1


def test_the_real_test_split_lists_ids_that_this_fixture_lacks(hml_fixture):
    data = HumanML3D(hml_fixture, split="test")
    assert len(data) == 0 and len(data.report.missing) == 4384
    assert data.report.missing[:2] == ["004822", "014457"]
    assert "missing: 4384 listed but without a file (e.g. 004822" in data.report.summary()
    assert data.available_splits() == ["test"]


def test_real_mean_std_normalise_and_round_trip(hml_fixture):
    data = HumanML3D(hml_fixture, texts=False)
    mean, std = data.mean_std()
    assert mean.shape == std.shape == (263,) and mean.dtype == np.float32
    clip = data.get("012314").features
    normed = data.normalize(clip)
    np.testing.assert_allclose(normed, (clip - mean) / std, rtol=1e-6)
    np.testing.assert_allclose(data.denormalize(normed), clip, atol=1e-5)


def test_motion_only_mode_needs_no_caption_files(hml_fixture):
    data = HumanML3D(hml_fixture, texts=False)
    (entry,) = list(data)
    assert entry.captions == [] and data.report.ok


def test_mirrored_ids_start_with_M():
    assert is_mirrored("M012314") and not is_mirrored("012314")
    assert base_id("M012314") == "012314" and base_id("012314") == "012314"


# ---- captions and segments ------------------------------------------------------------------
def test_caption_lines_parse_times_and_nan_as_whole_clip():
    cap = parse_caption_line("a man jumps#a/DET man/NOUN jump/VERB#1.5#4.0", "t.txt", 1)
    assert cap == Caption("a man jumps", ("a/DET", "man/NOUN", "jump/VERB"), 1.5, 4.0)
    assert not cap.whole_clip
    assert parse_caption_line("x#x/NOUN#nan#nan", "t.txt", 1).whole_clip
    assert parse_caption_line("a #1 hit#hit/NOUN#0.0#0.0", "t.txt", 1).text == "a #1 hit"


def test_captions_with_a_span_become_deterministically_named_segments(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 150})
    (root / "texts" / "000001.txt").write_text("\n".join([
        build.caption("whole clip"),
        build.caption("walks then stops", 1.0, 3.5),
        build.caption("walking and stopping", 1.0, 3.5),
        build.caption("too short", 0.5, 2.0),
    ]))
    data = HumanML3D(root)
    entries = {e.name: e for e in data}
    assert list(entries) == ["000001", "000001_seg1_3.5"]
    seg = entries["000001_seg1_3.5"]
    assert seg.clip_id == "000001" and seg.start_frame == 20 and seg.length == 50
    np.testing.assert_array_equal(seg.features, entries["000001"].features[20:70])
    assert [c.text for c in seg.captions] == ["walks then stops", "walking and stopping"]
    assert data.report.filtered == 1 and data.report.ok
    assert data.get("000001_seg1_3.5").length == 50 and segment_name("000001", 1.0, 3.5) == "000001_seg1_3.5"


def test_a_file_with_only_segment_captions_has_no_whole_clip_entry(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000002": 120})
    (root / "texts" / "000002.txt").write_text(build.caption("kicks", 0.0, 3.0))
    data = HumanML3D(root)
    assert [e.name for e in data] == ["000002_seg0_3"]
    with pytest.raises(KeyError, match="no whole-clip entry"):
        data.get("000002")
    with pytest.raises(KeyError, match="not an id"):
        data.get("999999")


def test_reading_is_lazy_a_bad_file_surfaces_only_when_reached(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60, "000002": 60})
    np.save(root / "new_joint_vecs" / "000002.npy", np.zeros((60, 5)))
    data = HumanML3D(root, strict=True)
    first = next(iter(data))
    assert first.name == "000001"
    with pytest.raises(InputError, match="000002.npy: wrong shape"):
        list(data)


# ---- rejections -----------------------------------------------------------------------------
def _bad_tree(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60, "000002": 60, "000003": 60, "000004": 30, "000005": 60,
                                      "000006": 60, "000007": 60, "000008": 60},
                           splits={"train": ["000001", "000002", "000003", "000004", "000005", "000006",
                                             "000007", "000008", "000009", "../etc/passwd"]})
    np.save(root / "new_joint_vecs" / "000002.npy", np.zeros((60, 262)))
    nan = build.features(60)
    nan[10, 4] = np.nan
    np.save(root / "new_joint_vecs" / "000003.npy", nan)
    (root / "texts" / "000005.txt").unlink()
    (root / "texts" / "000006.txt").write_text("\n\n")
    (root / "texts" / "000007.txt").write_bytes("une personne marche#x/NOUN#0#0".encode("latin-1") + b"\xe9\xff")
    (root / "texts" / "000008.txt").write_text(build.caption() + "\nno separators here\n")
    return root


def test_every_problem_is_reported_and_the_good_files_still_load(tmp_path, build):
    data = HumanML3D(_bad_tree(tmp_path, build), split="train")
    names = [e.name for e in data]
    assert names == ["000001", "000008"]  # 000008 keeps its good caption line
    report = data.report
    assert report.missing == ["000009"]
    assert report.counts() == {"unsafe name": 1, "wrong shape": 1, "non-finite values": 1, "too few frames": 1,
                               "missing caption file": 1, "empty caption file": 1,
                               "caption file is not UTF-8": 1, "malformed caption line": 1}
    assert report.loaded == 2
    assert "skipped: 8" in report.summary() and "missing: 1" in report.summary()


@pytest.mark.parametrize("clip_id, message", [
    ("000002", r"new_joint_vecs/000002.npy: wrong shape; expected \(T, 263\) features; found \(60, 262\)"),
    ("000003", r"new_joint_vecs/000003.npy: non-finite values; .*found 1 NaN and 0 inf values, first in frame 10"),
    ("000004", r"new_joint_vecs/000004.npy: too few frames; expected at least 40 frames; found 30"),
    ("000005", r"texts/000005.txt: missing caption file"),
    ("000006", r"texts/000006.txt: empty caption file"),
    ("000007", r"texts/000007.txt: caption file is not UTF-8; expected UTF-8 text; found byte 0xe9 at offset 30"),
    ("000008", r"texts/000008.txt: malformed caption line; field line 2; expected caption#tokens#from#to"),
])
def test_each_rejection_names_the_file_and_the_problem(tmp_path, build, clip_id, message):
    data = HumanML3D(_bad_tree(tmp_path, build), split="train")
    with pytest.raises(InputError, match=message):
        data.entries_for(clip_id)


def test_strict_mode_raises_the_first_problem(tmp_path, build):
    root = _bad_tree(tmp_path, build)
    with pytest.raises(InputError, match=r"new_joint_vecs/000009.npy: missing file; field id 000009"):
        HumanML3D(root, split="train", strict=True)
    (root / "train.txt").write_text("000001\n../etc/passwd\n000009\n")
    with pytest.raises(InputError, match=r"train.txt: unsafe name; found '../etc/passwd'"):
        HumanML3D(root, split="train", strict=True)
    (root / "train.txt").write_text("000001\n000002\n")
    data = HumanML3D(root, split="train", strict=True)
    with pytest.raises(InputError, match="000002.npy: wrong shape"):
        list(data)


@pytest.mark.parametrize("line, problem", [
    ("a man walks#a/DET man/NOUN#0.0", "field line 1; expected caption#tokens#from#to"),
    ("a man walks#a man#0.0#0.0", "field line 1 (tokens); expected space-separated word/POS tokens; found 'a'"),
    ("a man walks#a/DET#soon#0.0", "field line 1 (from); expected seconds >= 0 or nan; found 'soon'"),
    ("a man walks#a/DET#0.0#-2", "field line 1 (to)"),
    ("#a/DET#0.0#0.0", "expected a caption"),
])
def test_malformed_caption_lines_are_named_by_line(line, problem):
    with pytest.raises(InputError, match="t.txt: malformed caption line") as err:
        parse_caption_line(line, "t.txt", 1)
    assert problem in str(err.value)


def test_too_long_clips_are_rejected_like_the_reference_loader(tmp_path, build):
    data = HumanML3D(build.humanml3d(tmp_path, {"000001": 200}))
    assert list(data) == []
    assert "000001.npy: too many frames; expected fewer than 200 frames" in data.report.details()[0]


def test_missing_or_misshaped_statistics_are_clear_errors(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60}, stats=False)
    with pytest.raises(InputError, match=r"Mean.npy: bad normalisation statistics: missing file; expected \(263,\)"):
        HumanML3D(root).mean_std()
    np.save(root / "Mean.npy", np.zeros(263, np.float32))
    np.save(root / "Std.npy", np.ones((1, 263), np.float32))
    with pytest.raises(InputError, match=r"Std.npy: bad normalisation statistics: wrong shape; .*found \(1, 263\)"):
        HumanML3D(root).normalize(np.zeros((5, 263)))
    np.save(root / "Std.npy", np.zeros(263, np.float32))
    with pytest.raises(InputError, match="Std.npy: bad normalisation statistics: std must be > 0"):
        HumanML3D(root).mean_std()


def test_statistics_problems_lists_every_bad_file_with_what_was_expected_and_found(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60}, stats=False)
    data = HumanML3D(root)
    # A folder read for its prompts or clips needs no Mean/Std: reading the clips never asks for them.
    assert [e.name for e in data] == ["000001"] and data.report.ok
    missing = data.statistics_problems()
    assert [(e.source, e.problem, e.found) for e in missing] == [
        (str(root / "Mean.npy"), "bad normalisation statistics: missing file", "no file"),
        (str(root / "Std.npy"), "bad normalisation statistics: missing file", "no file")]
    assert all(e.expected.startswith("(263,)") for e in missing)
    mean, std = np.zeros(263, np.float32), np.ones(263, np.float32)
    mean[5] = np.nan
    std[[7, 9]] = [0.0, -1.0]
    np.save(root / "Mean.npy", mean)
    np.save(root / "Std.npy", std)
    bad = HumanML3D(root).statistics_problems()
    assert [(Path(e.source).name, e.problem) for e in bad] == [
        ("Mean.npy", "bad normalisation statistics: non-finite values"),
        ("Std.npy", "bad normalisation statistics: std must be > 0")]
    assert bad[0].expected == "finite float32 values" and bad[0].found == "1 values (e.g. index 5: nan)"
    assert bad[1].expected.startswith("every value > 0") and bad[1].found == "2 values <= 0 (e.g. index 7: 0)"
    np.save(root / "Mean.npy", np.zeros((263, 1), np.float32))
    (root / "Std.npy").write_bytes(b"not a npy file")
    shape, unreadable = HumanML3D(root).statistics_problems()
    assert (shape.problem, shape.expected, shape.found) == ("bad normalisation statistics: wrong shape", "(263,)",
                                                            "(263, 1)")
    assert unreadable.source == str(root / "Std.npy")
    assert unreadable.problem == "bad normalisation statistics: unreadable file" and unreadable.found
    np.save(root / "Mean.npy", np.zeros(263))  # float64 is fine: read as float32
    np.save(root / "Std.npy", np.full(263, 0.5))
    good = HumanML3D(root)
    assert good.statistics_problems() == [] and good.mean_std()[1].dtype == np.float32


def test_layout_errors_name_the_root_or_split_file(tmp_path, build):
    with pytest.raises(InputError, match="not a HumanML3D directory"):
        HumanML3D(tmp_path)
    root = build.humanml3d(tmp_path, {"000001": 60})
    with pytest.raises(InputError, match="val.txt: missing split file"):
        HumanML3D(root, split="val")


def test_mismatched_joints_reject_the_clip(tmp_path, build):
    root = build.humanml3d(tmp_path, {"000001": 60})
    (root / "new_joints").mkdir()
    np.save(root / "new_joints" / "000001.npy", np.zeros((59, 22, 3), np.float32))
    data = HumanML3D(root, load_joints=True)
    assert list(data) == []
    assert "new_joints/000001.npy: wrong shape; expected 60 frames like its feature file; found 59" \
        in data.report.details()[0]
