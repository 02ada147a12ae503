"""The text-chunk contract the driver's precompute and the workers share: which cache entry holds which prompt."""
from __future__ import annotations

from hyperlora_core.pipeline.precompute import TEXT_CHUNK, chunk_of, chunk_texts, text_chunks


def test_every_text_is_found_in_the_chunk_the_precompute_wrote_it_into():
    texts = [f"prompt {i}" for i in range(23)]
    for size in (1, 4, 7, 23, 64):
        chunks = dict(text_chunks(texts, size))
        assert sum(len(c) for c in chunks.values()) == len(texts)
        for i, t in enumerate(texts):
            c, row = chunk_of(i, size)
            assert chunks[c][row] == t and chunk_texts(texts, c, size) == chunks[c]


def test_the_default_chunk_is_the_workers_and_the_drivers():
    from hyperlora_core.pipeline.worker import WorkerSettings

    assert text_chunks([str(i) for i in range(TEXT_CHUNK + 1)])[1] == (1, [str(TEXT_CHUNK)])
    assert WorkerSettings.__dataclass_fields__["text_chunk"].default == TEXT_CHUNK
