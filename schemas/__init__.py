"""Versioned Arrow schemas of what the pipeline writes (clip shards, error tables) and the run manifest."""
from .clip_shard import (CLIP_SHARD_SCHEMA, CLIP_SHARD_SCHEMA_V2, CLIP_SHARD_VERSION, JOBS, METRIC_COLUMNS,
                         MOTION_COLUMNS, REQUIRED_CLIP_COLUMNS, SCHEMA_VERSION_KEY, SCORE_COLUMNS, SCORER_COLUMNS,
                         schema_for_version)
from .errors_table import ERROR_STAGES, ERRORS_SCHEMA, ERRORS_VERSION, ERRORS_VERSION_KEY
from .manifest import MANIFEST_COUNTS, MANIFEST_VERSION, manifest_problem

__all__ = [
    "CLIP_SHARD_SCHEMA", "CLIP_SHARD_VERSION", "SCHEMA_VERSION_KEY", "REQUIRED_CLIP_COLUMNS", "MOTION_COLUMNS",
    "METRIC_COLUMNS", "SCORE_COLUMNS", "SCORER_COLUMNS", "CLIP_SHARD_SCHEMA_V2", "schema_for_version", "JOBS",
    "ERRORS_SCHEMA", "ERRORS_VERSION", "ERRORS_VERSION_KEY", "ERROR_STAGES",
    "MANIFEST_VERSION", "MANIFEST_COUNTS", "manifest_problem",
]
