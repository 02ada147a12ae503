"""The numbers a small run writes are pinned: a refactor of the pipeline must not change a single clip.

The bundle is freshly initialised from a seed (not the shipped weights, which are retrained from time to
time), so the pin changes only when the model code, the sampler, the plan or the shard writer changes —
which is exactly when a user's clips would change too. The pin is a fingerprint held to float rounding, not
the bytes: float32 bytes differ between CPUs. Update it only for a deliberate change, and say so in the commit.

How far rounding moves it was measured by running this test's job under three instruction sets of one AMD EPYC
host (``ATEN_CPU_CAPABILITY``, ``DNNL_MAX_CPU_ISA``, ``MKL_ENABLE_INSTRUCTIONS`` set to AVX-512, AVX2, SSE4): at
the paper's CFG (w_text 7.5) a random-weight model amplified it to 4.6e-4 of the fingerprints' scale, more than
two of its styles differ by; at w_text = w_style = 1.5 with style guidance it stays at 1.2e-5, while two styles'
clips of one prompt differ by 1.1e-3 to 4.9e-3. So the pinned run samples at 1.5 / 1.5, with the HyperLoRA's B
heads drawn from a seed (at their zero init every style gives the unstylized FiLM), and the tolerance is 1e-4.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.job import prepare
from hyperlora_core.pipeline.precompute import UNCOND_KEY_TEXTS, style_task, text_chunks, text_task
from hyperlora_core.shards.read import read_shard
from hyperlora_core.shards.write import shard_url
from hyperlora_core.pipeline.worker import ShardWorker, WorkerSettings

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

PINNED_CLIP_IDS = [4095669075974607791, 8421117689493061620, 3363187214007176104, 4006712236125890011,
                   1509297242867347117, 2611617006446056601]
# fingerprint() of each clip's joints, measured on an AMD EPYC host with AVX-512 (1.2e-5 of the scale from its
# AVX2 and SSE4 kernels, see the module doc).
PINNED_FINGERPRINTS = [
    [81.81036049082223, -77.64573142600278, -12.393234698026404],
    [82.03820322444881, -77.11655198288585, -12.628090368864036],
    [143.90844839810086, 256.6470734094321, 205.77434400240776],
    [-134.2769505306866, 55.2695230247144, -183.34135784568724],
    [-135.559012947618, 55.26871237935447, -180.94075054842006],
    [-230.15666698804682, -192.0820288413666, -486.1312978649191],
]


def fingerprint(joints: np.ndarray) -> list[float]:
    """Three fixed random projections of a clip's joints (m): any change of the numbers beyond float
    rounding moves them, while float32 rounding, which differs between CPUs (SIMD kernels) and thread
    counts, moves them by ~1e-6 of their scale."""
    flat = np.asarray(joints, dtype=np.float64).reshape(-1)
    w = np.random.default_rng(len(flat)).standard_normal((3, len(flat)))
    return (w @ flat).tolist()


def test_a_small_run_writes_the_pinned_joints(tmp_path, tiny_corpus):
    corpus_mean = np.zeros(263, np.float32)
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=7, mean=torch.from_numpy(corpus_mean),
                                std=torch.ones(263))
    g = torch.Generator().manual_seed(11)
    with torch.no_grad():  # live B heads: each style moves the FiLM tables
        for m in bundle.hyperlora.modules():
            if hasattr(m, "head_B"):
                m.head_B[-1].weight.copy_(0.02 * torch.randn(m.head_B[-1].weight.shape, generator=g))
    bundle.save(tmp_path / "weights")
    cfg = AugmentConfig(out=str(tmp_path / "out"), corpus=str(tiny_corpus), weights=str(tmp_path / "weights"),
                        prompts=2, styles=2, variants=1, steps=3, batch_size=4, shard_size=8, scorers="none", include_unstylized=True)
    job = prepare(cfg, log=lambda _: None)
    sampler = cfg.sampler_config().replace(w_text=1.5, w_style=1.5)
    chunks = [t for _, t in text_chunks(job.plan.texts(), 256)] + [list(UNCOND_KEY_TEXTS)]
    text_task(cfg.weights, job.model_hash, chunks, job.cache)
    style_task(cfg.weights, job.model_hash, [(s.id, s.features) for s in job.styles], sampler, job.cache)
    settings = WorkerSettings(out=cfg.out, cache=job.cache, weights=cfg.weights, sampler=sampler,
                              batch_size=cfg.batch_size, write_features=cfg.write_features, text_chunk=256,
                              scorers=cfg.scorers)
    worker = ShardWorker(job.plan, settings)
    for k in job.pending:
        worker.run_shard(k)
    arrays = read_shard(shard_url(cfg.out, 0))
    assert len(arrays) == len(job.plan) == 6  # 2 prompts x (2 styles + unstylized) x 1 variant
    ids = [int(i) for i in arrays.clip_id]
    assert ids == PINNED_CLIP_IDS
    got = [fingerprint(j) for j in arrays.joints]
    scale = max(abs(v) for f in PINNED_FINGERPRINTS for v in f)
    np.testing.assert_allclose(got, PINNED_FINGERPRINTS, rtol=0, atol=1e-4 * scale)
