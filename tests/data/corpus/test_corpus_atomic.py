"""The corpus folder appears whole or not at all, and the writer's worker processes die with it.

Writers that must be killed run in a subprocess (a small script beside the test) whose clip jobs are
slowed down, so the kill lands while clips are being written; the other tests call the writer here.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from hyperlora_core.data.corpus import writer
from hyperlora_core.data.corpus.writer import MARKER, TMP_TAG, remove_stale_temporaries, write_corpus
from hyperlora_core.errors import InputError

SEED = 3
CLIPS, STYLE_CLIPS = 16, 2  # small; the script's delay makes the 16 content clips last a few seconds
DELAY_S = 0.3  # per clip, in the killed writers
WORKERS = 2

SCRIPT = '''
import functools, json, os, signal, sys, time

# Ctrl-C as a shell delivers it: a parent that ignores or blocks SIGINT (a test runner after Ray ran in-process
# may) would otherwise hand that on, and the writer would never see its KeyboardInterrupt.
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
signal.signal(signal.SIGINT, signal.default_int_handler)

from hyperlora_core.data.corpus import writer

# Top level, so the spawned workers (which import this file as __mp_main__) are slowed down too.
DELAY = float(os.environ.get("CORPUS_TEST_DELAY", "0"))
if DELAY:
    def _slowed(fn):
        @functools.wraps(fn)  # same name and module: the pool pickles the job by reference
        def job(args):
            time.sleep(DELAY)
            return fn(args)
        return job
    writer._content_job = _slowed(writer._content_job)
    writer._style_job = _slowed(writer._style_job)

if __name__ == "__main__":
    out, clips, style_clips, seed, workers = sys.argv[1], *map(int, sys.argv[2:6])
    summary = writer.write_corpus(out, clips, style_clips, seed, workers=workers)
    print(json.dumps({"reused": summary.reused}))
'''


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _temporaries(out: Path) -> list[Path]:
    return sorted(out.parent.glob(out.name + TMP_TAG + "*"))


def _start(tmp_path: Path, out: Path, clips: int, workers: int, delay: float) -> subprocess.Popen:
    script = tmp_path / "write_corpus_script.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "CORPUS_TEST_DELAY": str(delay), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, str(script), str(out), str(clips), str(STYLE_CLIPS), str(SEED),
                             str(workers)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(condition, proc: subprocess.Popen, what: str, timeout: float = 90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        if proc.poll() is not None:
            pytest.fail(f"the writer ended (status {proc.returncode}) before {what}:\n{proc.stderr.read()}")
        time.sleep(0.02)
    pytest.fail(f"no {what} after {timeout} s")


def _running(procs: list[psutil.Process]) -> list[psutil.Process]:
    """Those still running. A zombie counts as ended: it runs no code, and whether init reaps an
    orphan's zombie at once or a second later depends on the machine, not on the writer."""
    def running(p: psutil.Process) -> bool:
        try:
            return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False
    return [p for p in procs if running(p)]


def _kill_mid_write(tmp_path: Path, out: Path, sig: int, delay: float = DELAY_S,
                    limit: float = 2.0) -> tuple[list[psutil.Process], float]:
    """Start a writer with worker processes, send ``sig`` once clips are being written into its
    temporary folder, check that its children end within ``limit`` seconds; return them (as they
    were before the signal) and the seconds they took to go."""
    proc = _start(tmp_path, out, CLIPS, WORKERS, delay)
    children: list[psutil.Process] = []
    try:
        def writing() -> bool:
            return any(any((t / "humanml3d" / "new_joint_vecs").glob("*.npy")) for t in _temporaries(out))

        _wait_for(writing, proc, "clip file in a temporary folder")
        children = psutil.Process(proc.pid).children(recursive=True)
        workers = [c for c in children if "spawn_main" in " ".join(c.cmdline())]
        assert len(workers) == WORKERS, [c.cmdline() for c in children]
        assert not out.exists()  # nothing under the final name while writing
        sent = time.monotonic()
        proc.send_signal(sig)
        while _running(children) and time.monotonic() - sent < limit:
            time.sleep(0.005)
        took = time.monotonic() - sent
        alive = _running(children)
        assert alive == [], f"still running {limit} s after {signal.Signals(sig).name}: {[p.cmdline() for p in alive]}"
        proc.wait(timeout=30)  # reaped: its pid is no longer a live writer's
        return children, took
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for child in _running(children):  # only on failure: never leave the test's own workers behind
            child.kill()


def test_a_killed_writer_leaves_no_corpus_and_no_worker_and_the_rerun_writes_it_whole(tmp_path):
    out = tmp_path / "corpus"
    _kill_mid_write(tmp_path, out, signal.SIGKILL)
    assert not os.path.lexists(out)
    assert len(_temporaries(out)) == 1  # the dead writer's copy, left for the next writer to remove

    summary = write_corpus(out, CLIPS, STYLE_CLIPS, SEED, workers=1)
    assert not summary.reused and (out / MARKER).is_file()
    assert _temporaries(out) == []  # the dead writer's copy is gone
    fresh = tmp_path / "fresh"
    write_corpus(fresh, CLIPS, STYLE_CLIPS, SEED, workers=1)
    assert _digests(out) == _digests(fresh)  # the whole tree, byte for byte


def test_sigterm_ends_the_writer_and_its_workers(tmp_path):
    out = tmp_path / "corpus"
    _kill_mid_write(tmp_path, out, signal.SIGTERM)
    assert not os.path.lexists(out)


def test_ctrl_c_kills_the_workers_at_once_and_removes_the_temporary_folder(tmp_path):
    # Clips of 6 s each: ending within 3 s means the workers were killed, not waited for (a margin wide enough
    # for a loaded machine: with 1.5 s clips and a 1 s limit it failed once beside an apt install).
    out = tmp_path / "corpus"
    _kill_mid_write(tmp_path, out, signal.SIGINT, delay=6.0, limit=3.0)
    assert not os.path.lexists(out)
    assert _temporaries(out) == []  # a KeyboardInterrupt: the writer removes its own copy on the way out


def test_a_dead_writers_temporary_folder_is_removed_and_a_live_ones_kept(tmp_path):
    out = tmp_path / "corpus"
    ended = subprocess.Popen([sys.executable, "-c", "pass"])
    ended.wait()
    host = writer._host()
    dead = tmp_path / f"corpus{TMP_TAG}{host}-{ended.pid}-0123456789ab"
    live = tmp_path / f"corpus{TMP_TAG}{host}-{os.getpid()}-0123456789ab"
    remote = tmp_path / f"corpus{TMP_TAG}{host}x-{ended.pid}-0123456789ab"  # another host's pid means nothing here
    other = tmp_path / f"corpora{TMP_TAG}{host}-{ended.pid}-0123456789ab"  # another corpus's
    for folder in (dead, live, remote, other):
        (folder / "humanml3d" / "new_joint_vecs").mkdir(parents=True)
        (folder / "humanml3d" / "new_joint_vecs" / "000000.npy").write_bytes(b"half")
    summary = write_corpus(out, 2, 0, SEED, workers=1)
    assert not summary.reused and (out / MARKER).is_file()
    assert not dead.exists() and live.is_dir() and remote.is_dir() and other.is_dir()
    assert remove_stale_temporaries(out) == []


def test_two_concurrent_writers_end_with_one_complete_corpus(tmp_path):
    out = tmp_path / "corpus"
    procs = [_start(tmp_path, out, 8, 1, 0.05) for _ in range(2)]
    results = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, stderr
        results.append(json.loads(stdout.strip().splitlines()[-1]))
    assert sorted(r["reused"] for r in results) == [False, True]  # one wrote it, the other used it
    assert _temporaries(out) == []
    fresh = tmp_path / "fresh"
    write_corpus(fresh, 8, STYLE_CLIPS, SEED, workers=1)
    assert _digests(out) == _digests(fresh)


def test_the_writer_that_loses_the_rename_discards_its_copy_and_uses_the_winners(tmp_path, monkeypatch):
    out = tmp_path / "corpus"
    real_place = writer._place

    def other_writer_first(tmp, target, shown, wanted):
        # Another writer finishes the same corpus between this one's last file and its rename.
        monkeypatch.setattr(writer, "_place", real_place)
        assert not write_corpus(out, 3, 1, SEED, workers=1).reused
        return real_place(tmp, target, shown, wanted)

    monkeypatch.setattr(writer, "_place", other_writer_first)
    summary = write_corpus(out, 3, 1, SEED, workers=1)
    assert summary.reused and summary.n_clips == 3 and summary.frames > 0
    assert _temporaries(out) == [] and (out / MARKER).is_file()


def test_a_complete_corpus_is_used_as_it_is_and_other_folders_are_refused(tmp_path):
    out = tmp_path / "corpus"
    first = write_corpus(out, 3, 1, SEED, workers=1)
    before = _digests(out)
    again = write_corpus(out, 3, 1, SEED, workers=1)
    assert again.reused and not first.reused and _digests(out) == before
    assert (again.splits, again.actions, again.styles, again.frames) == \
           (first.splits, first.actions, first.styles, first.frames)
    with pytest.raises(InputError, match="holds a complete corpus of other arguments") as err:
        write_corpus(out, 4, 1, SEED, workers=1)
    assert "4 content clips" in err.value.expected and "3 content clips" in err.value.found
    # What an older writer killed midway left: clips in place, no corpus.json.
    half = tmp_path / "half"
    (half / "humanml3d" / "new_joint_vecs").mkdir(parents=True)
    with pytest.raises(InputError, match=f"no {MARKER}") as err:
        write_corpus(half, 3, 1, SEED, workers=1)
    assert err.value.source == str(half) and "humanml3d" in err.value.found
    assert "earlier version" in err.value.found and "delete the folder" in err.value.found
    empty = tmp_path / "empty"
    empty.mkdir()
    assert (write_corpus(empty, 3, 1, SEED, workers=1).out_dir, (empty / MARKER).is_file()) == (str(empty), True)
