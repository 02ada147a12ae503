"""Every row check of the shard writer, by its full message: where (row index and clip name), problem,
field, what was expected and what was found. A user reading a failed job's log gets this one line, so the
line is the behaviour: a bound moved by one, a field named wrongly or a value described wrongly is a bug.

Rows are synthetic (``conftest.make_row``): no model is needed.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.shards.write import build_errors_table, build_shard_table

from .conftest import FRAMES, make_error, make_row

W1 = "row 1 (clip 'clip_001')"


def refusal(rows, build=build_shard_table) -> str:
    with pytest.raises(InputError) as err:
        build(rows)
    return str(err.value)


def shard_refusal(**change) -> str:
    rows = [make_row(0), make_row(1)]
    rows[1].update(change)
    return refusal(rows)


def accepted(**change):
    rows = [make_row(0), make_row(1)]
    rows[1].update(change)
    return build_shard_table(rows)


# ---- integers: each column's inclusive range ------------------------------------------------------------
@pytest.mark.parametrize("name, lo, hi", [
    ("clip_id", 0, 2**63 - 1), ("seed", -1, 2**63 - 1), ("variant", 0, 2**31 - 1),
])
def test_integer_columns_accept_their_bounds_and_refuse_one_past_each(name, lo, hi):
    for ok in (lo, hi):
        assert accepted(**{name: ok}).column(name).to_pylist()[1] == ok
    for bad in (lo - 1, hi + 1):
        assert shard_refusal(**{name: bad}) == f"{W1}: out of range; field {name}; expected {lo} to {hi}; found {bad}"


def test_length_is_at_least_one_frame_and_below_2_to_the_31():
    one = make_row(1, frames=1)
    assert build_shard_table([make_row(0), one]).column("length").to_pylist() == [FRAMES, 1]
    zero = make_row(1, frames=1)
    zero["length"], zero["joints"], zero["features"] = 0, np.zeros(0, np.float32), None
    assert refusal([make_row(0), zero]) == f"{W1}: out of range; field length; expected 1 to 2147483647; found 0"
    assert shard_refusal(length=2**31) == (f"{W1}: out of range; field length; expected 1 to 2147483647; "
                                           f"found 2147483648")


def test_integers_are_refused_as_floats_bools_and_strings_and_taken_from_numpy():
    assert shard_refusal(seed=1.0) == f"{W1}: wrong type; field seed; expected an integer; found float 1.0"
    assert shard_refusal(variant=np.bool_(True)) == f"{W1}: wrong type; field variant; expected an integer; found bool np.True_"
    assert shard_refusal(variant=False) == f"{W1}: wrong type; field variant; expected an integer; found bool False"
    assert shard_refusal(clip_id="7") == f"{W1}: wrong type; field clip_id; expected an integer; found str '7'"
    table = accepted(seed=np.int64(-1), variant=np.int32(3))
    assert table.column("seed").to_pylist()[1] == -1 and table.column("variant").to_pylist()[1] == 3


def test_a_long_value_is_described_by_its_type_and_first_60_characters():
    text = "x" * 70
    assert shard_refusal(seed=text) == (f"{W1}: wrong type; field seed; expected an integer; "
                                        f"found str {repr(text)[:60]}...")
    exact = "y" * 58  # repr adds two quotes: 60 characters, shown whole
    assert shard_refusal(seed=exact) == f"{W1}: wrong type; field seed; expected an integer; found str {exact!r}"
    over = "z" * 59  # 61 characters: cut
    assert shard_refusal(seed=over) == (f"{W1}: wrong type; field seed; expected an integer; "
                                        f"found str {repr(over)[:60]}...")


# ---- scalars: missing, null, strings ------------------------------------------------------------------
def test_a_missing_required_scalar_names_its_arrow_type():
    rows = [make_row(0), make_row(1)]
    del rows[1]["seed"]
    assert refusal(rows) == f"{W1}: missing field; field seed; expected a int64 value; found no key"
    rows = [make_row(0), make_row(1)]
    del rows[1]["prompt"]
    assert refusal(rows) == f"{W1}: missing field; field prompt; expected a string value; found no key"


def test_a_null_required_scalar_is_refused_and_a_left_out_nullable_one_is_null():
    assert shard_refusal(fps=None) == f"{W1}: null value; field fps; expected a float value; found None"
    assert shard_refusal(model_hash=None) == f"{W1}: null value; field model_hash; expected a string value; found None"
    rows = [make_row(0), make_row(1)]
    for key in ("style_id", "style_label", "source_id", "style_similarity", "style_pred_label", "style_pred_prob",
                "style_ref_prob", "text_match_distance", "scorer_hash"):
        rows[1].pop(key)
    table = build_shard_table(rows)
    assert table.column("style_pred_prob").to_pylist()[1] is None
    assert table.column("scorer_hash").to_pylist()[1] is None and table.column("source_id").to_pylist()[1] is None


def test_strings_must_be_strings():
    assert shard_refusal(prompt=5) == f"{W1}: wrong type; field prompt; expected a string; found int 5"
    assert shard_refusal(style_label=b"Zombie") == (f"{W1}: wrong type; field style_label; expected a string; "
                                                    f"found bytes b'Zombie'")


def test_numbers_accept_integers_and_numpy_floats_as_floats():
    assert accepted(fps=0.5).column("fps").to_pylist()[1] == 0.5  # any positive rate, below 1 fps too
    table = accepted(fps=30, mean_jerk=np.float32(0.25))
    assert table.column("fps").to_pylist()[1] == 30.0 and table.column("mean_jerk").to_pylist()[1] == 0.25
    assert shard_refusal(mean_jerk=None) == f"{W1}: null value; field mean_jerk; expected a float value; found None"


# ---- names, jobs and the row itself -------------------------------------------------------------------
def test_a_row_that_is_not_a_dict_is_named_by_its_index_alone():
    assert refusal([make_row(0), [("clip_id", 1)]]) == "row 1: wrong type; expected a dict of column values; found list"


def test_a_row_whose_name_is_not_a_string_is_named_by_its_index_alone():
    assert shard_refusal(name=3) == "row 1: wrong type; field name; expected a string; found int 3"


def test_unknown_keys_are_listed_sorted_and_counted():
    assert shard_refusal(zeta=1, alpha=2) == (f"{W1}: unknown field; field alpha, zeta; "
                                              f"expected only the schema's columns; found 2 other keys")


@pytest.mark.parametrize("name", ["", ".", "..", "a/b", "clip 1"])
def test_names_that_cannot_be_file_stems_are_refused(name):
    assert shard_refusal(name=name) == (f"row 1 (clip {name!r}): unsafe name; field name; "
                                        f"expected a file-safe name of [A-Za-z0-9._-]; found {name!r}")


def test_the_job_is_augment_or_transfer():
    assert accepted(job="transfer", seed=-1).column("job").to_pylist() == ["augment", "transfer"]
    assert shard_refusal(job="Augment") == (f"{W1}: unknown value; field job; expected augment | transfer; "
                                            f"found 'Augment'")


# ---- frame rate and scores ------------------------------------------------------------------------------
@pytest.mark.parametrize("fps", [0.0, -20.0, float("inf"), float("nan")])
def test_the_frame_rate_is_positive_and_finite(fps):
    assert shard_refusal(fps=fps) == f"{W1}: out of range; field fps; expected a positive frame rate; found {fps}"


def test_probabilities_allow_float32_rounding_above_one_and_nothing_below_zero():
    for name in ("style_pred_prob", "style_ref_prob"):
        assert accepted(**{name: 1.0 + 1e-5}).column(name).to_pylist()[1] == pytest.approx(1.0 + 1e-5)
        assert accepted(**{name: 0.0}).column(name).to_pylist()[1] == 0.0
        for bad in (1.0 + 2e-5, -1e-9, float("inf")):
            assert shard_refusal(**{name: bad}) == (f"{W1}: out of range; field {name}; expected 0.0 to 1.00001; "
                                                    f"found {bad}")


def test_a_text_match_distance_is_non_negative_and_finite():
    assert accepted(text_match_distance=0.0).column("text_match_distance").to_pylist()[1] == 0.0
    for bad in (-0.5, float("inf")):
        assert shard_refusal(text_match_distance=bad) == (f"{W1}: out of range; field text_match_distance; "
                                                          f"expected 0.0 to inf; found {bad}")


# ---- arrays -------------------------------------------------------------------------------------------
def test_missing_and_null_joints_are_told_apart():
    rows = [make_row(0), make_row(1)]
    del rows[1]["joints"]
    assert refusal(rows) == f"{W1}: missing field; field joints; expected (8, 22, 3) joints; found nothing"
    assert shard_refusal(joints=None) == f"{W1}: null value; field joints; expected (8, 22, 3) joints; found nothing"


def test_frames_given_flat_or_shaped_are_stored_the_same():
    rows = [make_row(0), make_row(1)]
    flat = [dict(r, joints=r["joints"].reshape(-1), features=r["features"].reshape(-1)) for r in rows]
    assert build_shard_table(flat).equals(build_shard_table(rows))


def test_a_features_array_of_the_wrong_length_or_shape_says_what_it_should_be():
    assert shard_refusal(features=np.zeros(FRAMES * 263 + 1)) == (
        f"{W1}: length mismatch; field features; expected length*263 = 2104 values; found 2105")
    assert shard_refusal(features=np.zeros((FRAMES, 263, 1))) == (
        f"{W1}: wrong shape; field features; expected (8, 263) (length 8) or flat; found (8, 263, 1)")


def test_non_finite_frames_are_counted_and_located_by_frame():
    joints = make_row(1)["joints"]
    joints[5, 0, 0], joints[6, 1, 2], joints[7, 3, 1] = np.inf, -np.inf, np.nan
    assert shard_refusal(joints=joints) == (f"{W1}: non-finite values; field joints; expected finite numbers; "
                                            f"found 1 NaN and 2 inf values, first in frame 5")
    features = make_row(1)["features"]
    features[2, 262] = np.nan
    assert shard_refusal(features=features) == (f"{W1}: non-finite values; field features; expected finite "
                                                f"numbers; found 1 NaN and 0 inf values, first in frame 2")


def test_float64_beyond_float32_range_is_refused_as_infinite_without_a_warning():
    joints = make_row(1)["joints"].astype(np.float64)
    joints[1, 0, 0] = 1e300
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the refusal is the whole report: no numpy overflow warning beside it
        assert shard_refusal(joints=joints) == (f"{W1}: non-finite values; field joints; expected finite numbers; "
                                                f"found 0 NaN and 1 inf values, first in frame 1")


def test_embeddings_are_1d_finite_and_located_by_index():
    assert shard_refusal(style_embedding=np.zeros((8, 8))) == (
        f"{W1}: wrong shape; field style_embedding; expected a 1-D vector; found (8, 8)")
    vec = np.zeros(64, np.float32)
    vec[[9, 40]] = np.nan
    assert shard_refusal(generated_style_embedding=vec) == (
        f"{W1}: non-finite values; field generated_style_embedding; expected finite numbers; "
        f"found 2 NaN and 0 inf values, first at index 9")
    assert shard_refusal(style_embedding=np.array(["a"] * 64)) == (
        f"{W1}: wrong dtype; field style_embedding; expected real numbers; found <U1")


def test_a_generated_style_embedding_is_required_but_may_be_empty():
    rows = [make_row(0), make_row(1)]
    del rows[1]["generated_style_embedding"]
    assert refusal(rows) == (f"{W1}: missing field; field generated_style_embedding; "
                             f"expected a 1-D vector (may be empty); found nothing")
    assert shard_refusal(generated_style_embedding=None) == (
        f"{W1}: missing field; field generated_style_embedding; expected a 1-D vector (may be empty); found nothing")
    table = accepted(generated_style_embedding=np.zeros(0, np.float32))
    assert table.column("generated_style_embedding").to_pylist()[1] == []


def test_optional_arrays_left_out_or_none_are_null():
    rows = [make_row(0), make_row(1)]
    del rows[1]["features"]
    rows[1]["style_embedding"] = None
    table = build_shard_table(rows)
    assert table.column("features").to_pylist()[1] is None
    assert table.column("style_embedding").to_pylist()[1] is None
    assert len(table.column("features").to_pylist()[0]) == FRAMES * 263


def test_embedding_widths_skip_empty_and_missing_vectors_and_name_the_first_row_of_the_width():
    rows = [make_row(0, style=False), make_row(1), make_row(2)]
    rows[0]["generated_style_embedding"] = np.zeros(0, np.float32)
    rows[2]["style_embedding"] = np.zeros(32, np.float32)
    assert refusal(rows) == ("row 2 (clip 'clip_002'): inconsistent embedding sizes; field style_embedding; "
                             "expected 64 values like row 1 (clip 'clip_001'); found 32")
    rows = [make_row(0), make_row(1)]
    rows[1]["generated_style_embedding"] = np.zeros(16, np.float32)
    assert refusal(rows) == (f"{W1}: inconsistent embedding sizes; field generated_style_embedding; "
                             f"expected 64 values like row 0 (clip 'clip_000'); found 16")


# ---- error tables ---------------------------------------------------------------------------------------
def test_error_rows_are_checked_like_clip_rows():
    def err_refusal(**change):
        rows = [make_error(0), make_error(1)]
        rows[1].update(change)
        return refusal(rows, build_errors_table)

    assert err_refusal(stage="render") == (f"{W1}: unknown value; field stage; "
                                           f"expected input | sample | decode | metrics | write; found 'render'")
    assert err_refusal(job="x") == f"{W1}: unknown value; field job; expected augment | transfer; found 'x'"
    assert err_refusal(name="a/b") == ("row 1 (clip 'a/b'): unsafe name; field name; "
                                       "expected a file-safe name of [A-Za-z0-9._-]; found 'a/b'")
    assert err_refusal(extra=1) == (f"{W1}: unknown field; field extra; expected only the schema's columns; "
                                    f"found 1 other keys")
    assert err_refusal(seed=-2) == f"{W1}: out of range; field seed; expected -1 to {2**63 - 1}; found -2"
    assert err_refusal(error=None) == f"{W1}: null value; field error; expected a string value; found None"
    rows = [make_error(0), make_error(1)]
    del rows[1]["style_id"]
    assert build_errors_table(rows).column("style_id").to_pylist() == ["ref_0", None]
