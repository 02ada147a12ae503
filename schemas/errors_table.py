"""Arrow schema of the error tables: one row per planned clip that could not be produced, v1.

A pipeline run writes them under ``errors/`` with the same file name as the shard the clip belonged
to, so that written rows plus error rows account for every planned clip. Columns, in order:

==========  ============  ==================================================================
column      type          meaning
==========  ============  ==================================================================
clip_id     int64         the planned clip's id (as in the clip shards)
name        string        its planned file-safe name
job         string        ``"augment"`` or ``"transfer"``
prompt_id   string        id of its prompt
style_id    string, null  id of its style reference; null for unstylized items
source_id   string, null  transfer only: id of the source clip
variant     int32         variant index
seed        int64         noise seed; ``-1`` for transfer
stage       string        where it failed: one of :data:`ERROR_STAGES`
error       string        the error message (an ``InputError`` names file, field, expected, found)
==========  ============  ==================================================================

The version sits in the Parquet metadata under ``hyperlora.errors_version``.
"""
from __future__ import annotations

import pyarrow as pa

ERRORS_VERSION = 1
ERRORS_VERSION_KEY = b"hyperlora.errors_version"
ERROR_STAGES = ("input", "sample", "decode", "metrics", "write")

ERRORS_SCHEMA = pa.schema(
    [
        pa.field("clip_id", pa.int64(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("job", pa.string(), nullable=False),
        pa.field("prompt_id", pa.string(), nullable=False),
        pa.field("style_id", pa.string()),
        pa.field("source_id", pa.string()),
        pa.field("variant", pa.int32(), nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("stage", pa.string(), nullable=False),
        pa.field("error", pa.string(), nullable=False),
    ],
    metadata={ERRORS_VERSION_KEY: str(ERRORS_VERSION).encode()},
)
