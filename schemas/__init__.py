"""Versioned Arrow schemas of what the pipeline writes (clip shards) and reads back."""
from .clip_shard import CLIP_SHARD_SCHEMA, CLIP_SHARD_VERSION, REQUIRED_CLIP_COLUMNS

__all__ = ["CLIP_SHARD_SCHEMA", "CLIP_SHARD_VERSION", "REQUIRED_CLIP_COLUMNS"]
