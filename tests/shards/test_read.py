"""Output shards, the read side: a written shard back as arrays, and a whole output concatenated in order.

Rows are synthetic (see ``conftest.py``): no model is needed.
"""
from __future__ import annotations

import json
from pathlib import Path

import fsspec
import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.shards.check import validate_output
from hyperlora_core.shards.read import read_output, read_shard
from hyperlora_core.shards.write import (build_errors_table, build_shard_table, errors_url, finished_shards,
                                            list_shards, shard_url, write_table_atomic)
from schemas import CLIP_SHARD_SCHEMA, METRIC_COLUMNS, SCHEMA_VERSION_KEY, SCORE_COLUMNS, SCORER_COLUMNS

from .conftest import FRAMES, make_error, make_row


# ---- round trip -------------------------------------------------------------------------------------
def test_rows_round_trip_through_table_file_and_arrays(out):
    rows = [make_row(0), make_row(1, style=False, features=False), make_row(2)]
    rows[2]["joints"] = rows[2]["joints"].reshape(-1)  # flat joints are accepted as well
    table = build_shard_table(rows)
    assert table.schema.equals(CLIP_SHARD_SCHEMA, check_metadata=True)
    url = write_table_atomic(table, shard_url(out, 3))
    assert url == shard_url(out, 3) and finished_shards(out) == {3}
    back = read_shard(url)
    assert len(back) == 3
    np.testing.assert_array_equal(back.clip_id, [0, 1, 2])
    assert back.clip_id.dtype == np.int64 and back.lengths.dtype == np.int32
    assert back.names == ["clip_000", "clip_001", "clip_002"] and back.jobs == ["augment"] * 3
    assert back.prompts == [r["prompt"] for r in rows] and back.prompt_ids == [r["prompt_id"] for r in rows]
    assert back.style_ids == ["ref_0", None, "ref_0"] and back.style_labels == ["Chicken", None, "Chicken"]
    assert back.source_ids == [None] * 3
    np.testing.assert_array_equal(back.variants, [0, 1, 0])
    np.testing.assert_array_equal(back.seeds, [1000, 1001, 1002])
    np.testing.assert_array_equal(back.fps, np.full(3, 20, np.float32))
    for i, row in enumerate(rows):
        assert back.joints[i].dtype == np.float32 and back.joints[i].shape == (FRAMES, 22, 3)
        np.testing.assert_array_equal(back.joints[i], np.reshape(row["joints"], (FRAMES, 22, 3)))
        np.testing.assert_array_equal(back.generated_style_embedding[i], row["generated_style_embedding"])
    np.testing.assert_array_equal(back.features[0], rows[0]["features"])
    assert back.features[1] is None
    assert back.style_embedding.shape == (3, 64) and np.isnan(back.style_embedding[1]).all()
    np.testing.assert_array_equal(back.style_embedding[0], rows[0]["style_embedding"])
    for m in METRIC_COLUMNS:
        expected = np.array([np.nan if r[m] is None else r[m] for r in rows], np.float32)
        np.testing.assert_array_equal(back.metrics[m], expected)  # NaN where null
    assert back.sampler == [{"steps": 50, "w_text": 7.5}] * 3 and back.model_hash == ["abc123"] * 3
    assert back.style_pred_labels == [r["style_pred_label"] for r in rows] and back.scorer_hash == ["def456"] * 3
    for m in SCORE_COLUMNS:
        expected = np.array([np.nan if r[m] is None else r[m] for r in rows], np.float32)
        np.testing.assert_array_equal(back.scores[m], expected)


def test_a_version_2_shard_without_scorer_columns_still_reads_and_validates(out):
    v2 = build_shard_table([make_row(0), make_row(1)])
    v2 = v2.select([n for n in v2.column_names if n not in SCORER_COLUMNS]).replace_schema_metadata(
        {SCHEMA_VERSION_KEY: b"2"})
    v3 = build_shard_table([make_row(2), make_row(3)])
    write_table_atomic(v2, shard_url(out, 0))
    write_table_atomic(v3, shard_url(out, 1))
    with fsspec.open(f"{out}/plan.json", "w") as f:
        json.dump({"planned": 4, "shards": 2}, f)
    back = read_output(out)
    assert back.style_pred_labels == [None, None, "Zombie", "Chicken"]
    assert np.isnan(back.scores["text_match_distance"][:2]).all()
    assert np.isfinite(back.scores["text_match_distance"][2:]).all()
    assert validate_output(out).ok


def test_a_version_3_shard_missing_a_scorer_column_is_refused(out):
    v3 = build_shard_table([make_row(0)])
    write_table_atomic(v3.drop_columns(["scorer_hash"]), shard_url(out, 0))
    with pytest.raises(InputError, match="missing column; field scorer_hash"):
        read_shard(shard_url(out, 0))


def test_an_empty_shard_is_a_valid_finished_shard(out):
    # A shard whose clips all failed is still written, so that a rerun sees it as done.
    write_table_atomic(build_shard_table([]), shard_url(out, 0))
    write_table_atomic(build_errors_table([make_error(0), make_error(1, "decode")]), errors_url(out, 0))
    with fsspec.open(f"{out}/plan.json", "w") as f:
        json.dump({"planned": 2, "shards": 1}, f)
    assert len(read_shard(shard_url(out, 0))) == 0
    report = validate_output(out)
    assert report.ok, report.summary()
    assert (report.rows, report.error_rows) == (0, 2)


def test_read_output_concatenates_shards_in_index_order(out):
    write_table_atomic(build_shard_table([make_row(5), make_row(6)]), shard_url(out, 1))
    write_table_atomic(build_shard_table([make_row(0, style=False)]), shard_url(out, 0))
    both = read_output(out)
    np.testing.assert_array_equal(both.clip_id, [0, 5, 6])
    assert both.style_embedding.shape == (3, 64) and np.isnan(both.style_embedding[0]).all()
    assert [j.shape for j in both.joints] == [(FRAMES, 22, 3)] * 3
    assert list_shards(out) == [shard_url(out, 0), shard_url(out, 1)]


def test_a_flipped_byte_inside_a_shard_fails_the_read_instead_of_giving_garbage(tmp_path):
    url = write_table_atomic(build_shard_table([make_row(i) for i in range(4)]), shard_url(str(tmp_path), 0))
    data = bytearray(Path(url).read_bytes())
    # Flip bytes in the middle of the file (the data pages; the footer at the end stays intact).
    mid = len(data) // 2
    for i in range(mid, mid + 100):
        data[i] ^= 0xFF
    Path(url).write_bytes(bytes(data))
    with pytest.raises(InputError) as err:
        read_shard(url)
    assert err.value.source == url
    assert not validate_output(str(tmp_path)).ok
