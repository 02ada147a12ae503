"""The per-clip judges: the style classifier (SRA) and the text–motion evaluator, their weights and I/O,
and :class:`~hyperlora_core.judges.scorer.ClipScorer`, which scores every clip a job writes.

Below both :mod:`hyperlora_core.pipeline` (which scores clips as it writes them) and
:mod:`hyperlora_core.eval` (protocol, metrics, report; it also trains these models). Real checkpoints:
:mod:`.smoodi` (SMooDi's classifier) and :mod:`.t2m` (the T2M evaluator).
"""
