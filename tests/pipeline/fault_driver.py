"""A job's driver steps without Ray (prepare, precompute, shards in turn, manifest), pausing at a named point so
a test can SIGKILL it there. Used by test_faults.py as a subprocess; not a test module.

    python tests/pipeline/fault_driver.py OUT CORPUS STOP_AT     # STOP_AT: plan | shard | manifest | none
"""
import sys
import time

from hyperlora_core.pipeline.config import AugmentConfig
from hyperlora_core.pipeline.job import prepare, write_manifest
from hyperlora_core.pipeline.local import local_worker


def pause(point: str, stop_at: str) -> None:
    if point == stop_at:
        print(f"AT {point}", flush=True)
        time.sleep(120)


def main(out: str, corpus: str, stop_at: str) -> None:
    cfg = AugmentConfig(out=out, corpus=corpus, prompts=2, styles=2, variants=2, steps=3, batch_size=4, shard_size=2)
    job = prepare(cfg, log=lambda _: None)
    worker = local_worker(job)  # precomputes first
    pause("plan", stop_at)
    summaries = []
    for k in job.pending:
        summaries.append(worker.run_shard(k))
        if len(summaries) == 1:
            pause("shard", stop_at)
    pause("manifest", stop_at)
    write_manifest(job, summaries, {"plan_s": 0.0, "connect_s": 0.0, "precompute_s": 0.0, "sample_s": 1.0,
                                    "total_s": 1.0}, {"actors": 0, "device": "cpu"})
    print(f"DONE {len(job.pending)} shards", flush=True)


if __name__ == "__main__":
    main(*sys.argv[1:4])
