"""Shared validation: .npy files load without unpickling, motion arrays are checked and cast to float32."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from hyperlora_core.arrays import (check_features, check_joints, classify_clip_array, is_safe_id, load_npy,
                                        safe_name)
from hyperlora_core.errors import InputError


def test_load_npy_returns_the_stored_array(tmp_path):
    arr = np.arange(12, dtype=np.float64).reshape(3, 4)
    np.save(tmp_path / "a.npy", arr)
    np.testing.assert_array_equal(load_npy(tmp_path / "a.npy"), arr)


def test_load_npy_never_unpickles_object_arrays(tmp_path):
    np.save(tmp_path / "obj.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="obj.npy: unreadable file") as err:
        load_npy(tmp_path / "obj.npy")
    assert "plain numeric .npy" in str(err.value)


def test_load_npy_refuses_a_plain_pickle_renamed_to_npy(tmp_path):
    (tmp_path / "evil.npy").write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(InputError, match="evil.npy: unreadable file"):
        load_npy(tmp_path / "evil.npy")


def test_load_npy_names_truncated_and_missing_files(tmp_path):
    np.save(tmp_path / "t.npy", np.zeros((10, 263)))
    (tmp_path / "t.npy").write_bytes((tmp_path / "t.npy").read_bytes()[:-100])
    with pytest.raises(InputError, match="t.npy: unreadable file"):
        load_npy(tmp_path / "t.npy")
    with pytest.raises(InputError, match="nope.npy: missing file"):
        load_npy(tmp_path / "nope.npy")


def test_load_npy_refuses_npz_archives_and_text_arrays(tmp_path):
    np.savez(tmp_path / "z.npy", a=np.zeros(3))  # savez appends .npz
    with pytest.raises(InputError, match="z.npy.npz: unreadable file.*npz archive"):
        load_npy(tmp_path / "z.npy.npz")
    np.save(tmp_path / "s.npy", np.array(["a", "b"]))
    with pytest.raises(InputError, match="s.npy: wrong dtype"):
        load_npy(tmp_path / "s.npy")


def test_check_features_casts_float64_to_contiguous_float32():
    arr = np.random.default_rng(0).normal(size=(50, 263))
    out = check_features(arr, "clip.npy")
    assert out.dtype == np.float32 and out.flags.c_contiguous
    np.testing.assert_allclose(out, arr, rtol=1e-6)
    assert check_features(np.ones((40, 263), dtype=np.int16), "ints.npy").dtype == np.float32


@pytest.mark.parametrize("shape", [(50,), (50, 262), (50, 22, 3), (50, 263, 1)])
def test_check_features_rejects_wrong_shapes_naming_file_and_shape(shape):
    with pytest.raises(InputError) as err:
        check_features(np.zeros(shape), "bad.npy")
    msg = str(err.value)
    assert msg.startswith("bad.npy: wrong shape") and str(shape) in msg and "(T, 263)" in msg


def test_non_finite_values_are_counted_and_the_first_bad_frame_named():
    arr = np.zeros((60, 263), np.float32)
    arr[7, 3] = np.nan
    arr[9, 0:2] = np.nan
    arr[30, 5] = np.inf
    with pytest.raises(InputError) as err:
        check_features(arr, "nan.npy")
    assert str(err.value) == ("nan.npy: non-finite values; expected finite numbers; "
                              "found 3 NaN and 1 inf values, first in frame 7")


def test_float64_values_beyond_float32_range_count_as_non_finite():
    arr = np.zeros((40, 263))
    arr[12, 0] = 1e300
    with pytest.raises(InputError, match="big.npy: non-finite values.*1 inf values, first in frame 12"):
        check_features(arr, "big.npy")


def test_frame_count_bounds_min_inclusive_max_exclusive():
    check_features(np.zeros((40, 263)), "ok.npy")
    with pytest.raises(InputError, match="short.npy: too few frames; expected at least 40 frames; found 39"):
        check_features(np.zeros((39, 263)), "short.npy")
    check_features(np.zeros((199, 263)), "ok.npy", max_frames=200)
    with pytest.raises(InputError, match="long.npy: too many frames; expected fewer than 200 frames; found 200"):
        check_features(np.zeros((200, 263)), "long.npy", max_frames=200)
    assert check_features(np.zeros((3, 263)), "tiny.npy", min_frames=1).shape == (3, 263)


def test_check_joints_checks_shape_values_and_length():
    assert check_joints(np.zeros((41, 22, 3)), "j.npy").dtype == np.float32
    with pytest.raises(InputError, match=r"j.npy: wrong shape; expected \(T, 22, 3\) joints; found \(41, 24, 3\)"):
        check_joints(np.zeros((41, 24, 3)), "j.npy")
    bad = np.zeros((41, 22, 3))
    bad[5, 2, 1] = np.nan
    with pytest.raises(InputError, match="first in frame 5"):
        check_joints(bad, "j.npy")
    with pytest.raises(InputError, match="too few frames"):
        check_joints(np.zeros((41, 22, 3)), "j.npy", min_frames=42)


def test_classify_clip_array_tells_features_from_joints_by_shape():
    assert classify_clip_array(np.zeros((10, 263))) == "features"
    assert classify_clip_array(np.zeros((10, 22, 3))) == "joints"
    with pytest.raises(InputError, match=r"x.npy: wrong shape.*found \(10, 24, 3\)"):
        classify_clip_array(np.zeros((10, 24, 3)), "x.npy")


def test_safe_name_keeps_safe_characters_and_replaces_the_rest():
    assert safe_name("M012314") == "M012314"
    assert safe_name("walk_seg1.5_4-b") == "walk_seg1.5_4-b"
    assert safe_name("../etc/passwd") == ".._etc_passwd"
    assert safe_name("a man walks/fast") == "a_man_walks_fast"
    assert safe_name(42) == "42"
    assert is_safe_id("012314") and not is_safe_id("a/b") and not is_safe_id("..")


@pytest.mark.parametrize("name", ["", ".", ".."])
def test_safe_name_refuses_names_that_are_not_file_names(name):
    with pytest.raises(InputError, match="unsafe name"):
        safe_name(name)
