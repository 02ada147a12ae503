"""The batch pipeline's Ray-free parts: planning, shard I/O (:mod:`.shards`) and the run manifest."""
