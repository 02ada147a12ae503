"""The shard writer's file helpers a resume relies on: which shards have errors files, how many rows a
finished file holds, whether a file is there, and removing a stale errors file.

Each runs on a local folder and on ``memory://`` (fsspec), as the pipeline does.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import fsspec
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.shards.write import (build_errors_table, build_shard_table, errored_shards, errors_url,
                                            file_exists, finished_shards, parquet_rows, remove_file, shard_url,
                                            write_table_atomic)

from .conftest import make_error, make_row


def _put(url: str, data: bytes) -> None:
    fs, path = fsspec.core.url_to_fs(url)
    fs.makedirs(path.rpartition("/")[0], exist_ok=True)
    with fs.open(path, "wb") as f:
        f.write(data)


def test_errored_shards_are_the_indices_of_errors_files_not_of_shard_files(out):
    assert errored_shards(out) == set()  # no output at all yet
    write_table_atomic(build_shard_table([make_row(0)]), shard_url(out, 0))
    write_table_atomic(build_errors_table([make_error(1)]), errors_url(out, 3))
    write_table_atomic(build_errors_table([make_error(2), make_error(4, "decode")]), errors_url(out, 12))
    _put(f"{out}/errors/.shard-000005.parquet.tmp-1234", b"half")  # a write in flight is not an errors file
    assert errored_shards(out) == {3, 12}
    assert finished_shards(out) == {0}


def test_parquet_rows_reads_the_count_from_the_footer(out):
    url = write_table_atomic(build_shard_table([make_row(i) for i in range(5)]), shard_url(out, 0))
    assert parquet_rows(url) == 5 and isinstance(parquet_rows(url), int)
    empty = write_table_atomic(build_shard_table([]), shard_url(out, 1))
    assert parquet_rows(empty) == 0  # an empty shard is a readable shard, not a missing one
    assert parquet_rows(errors_url(out, 0)) is None  # missing


def test_parquet_rows_is_none_for_a_file_a_resume_must_not_trust(out):
    url = write_table_atomic(build_shard_table([make_row(i) for i in range(3)]), shard_url(out, 0))
    fs, path = fsspec.core.url_to_fs(url)
    with fs.open(path, "rb") as f:
        whole = f.read()
    _put(url, whole[: len(whole) // 2])  # truncated: the footer is gone
    assert parquet_rows(url) is None
    _put(url, b"PAR1 not parquet at all")
    assert parquet_rows(url) is None
    _put(url, b"")
    assert parquet_rows(url) is None


def test_file_exists_says_whether_the_exact_file_is_there(out):
    url = shard_url(out, 2)
    assert file_exists(url) is False
    write_table_atomic(build_shard_table([make_row(0)]), url)
    assert file_exists(url) is True
    assert file_exists(shard_url(out, 3)) is False and file_exists(errors_url(out, 2)) is False


def test_remove_file_deletes_the_file_and_only_that_file(out):
    stale, kept = errors_url(out, 1), shard_url(out, 1)
    write_table_atomic(build_errors_table([make_error(0)]), stale)
    write_table_atomic(build_shard_table([make_row(0)]), kept)
    remove_file(stale)
    assert not file_exists(stale) and file_exists(kept)
    assert errored_shards(out) == set() and finished_shards(out) == {1}
    remove_file(stale)  # already gone: nothing to do, no error
    remove_file(errors_url(out, 9))


def _read_only(folder: Path) -> bool:
    """Make ``folder`` refuse deletions: chmod for a normal user; root ignores modes, so the immutable
    attribute (ext4 and most Linux filesystems). False when neither is possible here."""
    if os.geteuid() != 0:
        folder.chmod(0o500)
        return True
    return subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0


def _writable(folder: Path) -> None:
    if os.geteuid() != 0:
        folder.chmod(0o700)
    else:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True, check=True)


def test_remove_file_names_the_file_it_cannot_delete(tmp_path):
    url = errors_url(str(tmp_path / "run"), 0)
    write_table_atomic(build_errors_table([make_error(0)]), url)
    folder = Path(url).parent
    if not _read_only(folder):
        pytest.skip("this filesystem has no way to refuse a delete to root (chattr +i failed)")
    try:
        with pytest.raises(InputError) as err:
            remove_file(url)
    finally:
        _writable(folder)
    assert str(err.value).startswith(f"{url}: cannot delete; expected a writable location; found PermissionError: ")
    assert file_exists(url)
