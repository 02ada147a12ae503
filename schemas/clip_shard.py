"""Arrow schema of one row per generated (or restyled) clip, version 1.

Arrays are stored flat (row-major) with their frame count in ``length`` so that any Parquet reader
can load them: ``features`` is length*263 float32, ``joints`` is length*22*3 float32. The schema
version is written into the Parquet metadata under ``hyperlora.schema_version``.
"""
from __future__ import annotations

import pyarrow as pa

CLIP_SHARD_VERSION = 1
SCHEMA_VERSION_KEY = b"hyperlora.schema_version"

CLIP_SHARD_SCHEMA = pa.schema(
    [
        pa.field("clip_id", pa.int64(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("prompt", pa.string()),
        pa.field("style", pa.string()),
        pa.field("style_ref", pa.string()),
        pa.field("variant", pa.int32()),
        pa.field("seed", pa.int64()),
        pa.field("length", pa.int32(), nullable=False),
        pa.field("features", pa.list_(pa.float32()), nullable=False),
        pa.field("joints", pa.list_(pa.float32())),
        pa.field("foot_skating_ratio", pa.float32()),
        pa.field("foot_contact_ratio", pa.float32()),
        pa.field("ground_penetration", pa.float32()),
        pa.field("mean_jerk", pa.float32()),
        pa.field("root_path_length", pa.float32()),
        pa.field("mean_speed", pa.float32()),
    ],
    metadata={SCHEMA_VERSION_KEY: str(CLIP_SHARD_VERSION).encode()},
)

# What a reader of someone else's shards needs at the least to get a clip back.
REQUIRED_CLIP_COLUMNS = ("clip_id", "name", "length", "features")
