"""The batch pipeline's Ray-free parts: configuration, planning, precompute, the shard worker, the manifest.

Shard I/O is its own package, :mod:`hyperlora_core.shards`; the Ray wiring is :mod:`.ray_runner`.
"""
