"""Output shards of a run: the one package that writes, reads and checks them (docs/design.md §6).

- :mod:`.write`  names and URLs of an output's files, validated tables (rows → Arrow), atomic writing, listing
- :mod:`.read`   shards back into numpy arrays (:class:`ShardArrays`)
- :mod:`.check`  validating and summarising a whole output (``hyperlora validate`` / ``inspect``)
- :mod:`.table`  what the three share: listing, table-level checks of a written file

The Arrow schemas themselves are the top-level ``schemas`` package (versioned; they import nothing of
this project). Files are put down by :func:`hyperlora_core.fileio.atomic_write`. Nothing here imports Ray.
"""
from .check import ValidationReport, check_manifest, summarize_output, validate_output
from .read import ShardArrays, read_output, read_shard
from .write import (ERRORS_DIR, MANIFEST_FILE, PLAN_FILE, SHARD_DIR, build_errors_table, build_shard_table,
                    check_writable, errored_shards, errors_url, file_exists, finished_shards, list_shards,
                    remove_file, shard_name, shard_url, write_table_atomic)

__all__ = [
    "SHARD_DIR", "ERRORS_DIR", "PLAN_FILE", "MANIFEST_FILE", "shard_name", "shard_url", "errors_url",
    "build_shard_table", "build_errors_table", "write_table_atomic", "check_writable", "finished_shards",
    "errored_shards", "list_shards", "remove_file", "file_exists",
    "ShardArrays", "read_shard", "read_output",
    "ValidationReport", "validate_output", "summarize_output", "check_manifest",
]
