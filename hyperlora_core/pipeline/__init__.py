"""The batch pipeline's Ray-free parts: planning, shard I/O and the run manifest.

Shard I/O is :mod:`.shards` (names, building, writing), :mod:`.shard_read` (reading back) and
:mod:`.shard_check` (validating and summarising an output).
"""
