"""One writer per output: ``OUT/job.lock`` (docs/design.md §5, Reliability).

Two jobs writing one ``--out`` would each plan, skip the other's finished shards and sample the rest
twice, or — with different configs — race to write ``plan.json``. A job therefore holds a lock file for
its whole run. It records the holder (job, host, pid, the process's start time, when it started) and a
heartbeat that a thread refreshes every ``HEARTBEAT_S`` seconds.

* A second job finding a live holder is refused, naming it.
* A lock is **stale** — taken over, saying so — when its holder is gone: on the same host, its pid is not
  running, or runs a different process (the start time differs: the pid was reused); on another host
  (a shared filesystem or object store), its heartbeat is older than ``STALE_AFTER_S``.
* Taking over is safe against a third job doing the same: the stale file is removed only if it still
  holds the same token, and the new lock is created exclusively (``O_EXCL`` on local disks; on object
  stores a create-if-absent write where fsspec offers one (``mode="xb"``), else write-then-read-back,
  which narrows the race to one round trip).
* Release removes the file only while it holds our token, and removes folders the lock created when
  they are empty again, so a job refused right after locking leaves no empty output behind.
"""
from __future__ import annotations

import json
import os
import socket
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from typing import Callable

from fsspec.implementations.local import LocalFileSystem

from ..errors import InputError
from ..fileio import atomic_write, filesystem, json_bytes
from ..shards.write import check_writable

LOCK_FILE = "job.lock"
HEARTBEAT_S = 30.0
STALE_AFTER_S = 600.0  # a remote holder silent this long is taken for dead (20 missed heartbeats)


def _process_start(pid: int) -> str | None:
    """The kernel's start time of ``pid`` (Linux ``/proc``), which tells a reused pid apart; None elsewhere."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return fields[19].decode()  # field 22 of stat(5), counted after the ")" that ends the command name
    except (OSError, IndexError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True


@dataclass(frozen=True)
class Holder:
    job: str
    host: str
    pid: int
    process_start: str | None
    started: str
    heartbeat: float
    token: str

    def describe(self, now: float) -> str:
        return (f"{self.job} job, pid {self.pid} on {self.host}, started {self.started}, "
                f"last heartbeat {max(0.0, now - self.heartbeat):.0f} s ago")


def stale_reason(holder: Holder, now: float, host: str | None = None) -> str | None:
    """Why ``holder`` no longer holds its lock, or None while it does."""
    host = host or socket.gethostname()
    if holder.host == host:
        if not _alive(holder.pid):
            return f"pid {holder.pid} on {host} is not running"
        start = _process_start(holder.pid)
        if holder.process_start is not None and start is not None and start != holder.process_start:
            return f"pid {holder.pid} on {host} is another process now (started at tick {start}, not {holder.process_start})"
        return None
    if now - holder.heartbeat > STALE_AFTER_S:
        return f"no heartbeat from {holder.host} for {now - holder.heartbeat:.0f} s (> {STALE_AFTER_S:.0f} s)"
    return None


class OutputLock:
    """``with OutputLock(out, "augment"):`` — hold ``out``'s lock for the block (see the module docstring)."""

    def __init__(self, out: str, job: str, log: Callable[[str], None] = print, *, heartbeat_s: float = HEARTBEAT_S,
                 clock: Callable[[], float] = time.time):
        self.out = str(out).rstrip("/")
        self.url = f"{self.out}/{LOCK_FILE}"
        self.job, self.log, self.heartbeat_s, self.clock = job, log, heartbeat_s, clock
        self.fs, self.path = filesystem(self.url)
        self.token = uuid.uuid4().hex
        self._held = False
        self._made: list[str] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------------------------------ file
    def _holder(self) -> Holder:
        pid = os.getpid()
        return Holder(job=self.job, host=socket.gethostname(), pid=pid, process_start=_process_start(pid),
                      started=datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"), heartbeat=self.clock(),
                      token=self.token)

    def read(self) -> Holder | None:
        """The current holder; None when there is no lock file. An unreadable file is reported as such."""
        try:
            with self.fs.open(self.path, "rb") as f:
                doc = json.loads(f.read().decode("utf-8"))
            return Holder(**{k: doc[k] for k in Holder.__dataclass_fields__})
        except FileNotFoundError:
            return None
        except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            raise InputError(self.url, "unreadable job lock", expected="a lock written by a hyperlora job",
                             found=f"{type(exc).__name__}: {exc} (remove it by hand if no job writes {self.out})") from None

    def _create(self, doc: bytes) -> bool:
        """Create the lock file only if absent; whether we did."""
        if isinstance(self.fs, LocalFileSystem):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd, "wb") as f:
                f.write(doc)
                f.flush()
                os.fsync(f.fileno())
            return True
        try:
            with self.fs.open(self.path, "xb") as f:
                f.write(doc)
            return True
        except FileExistsError:
            return False
        except (ValueError, NotImplementedError, TypeError):
            pass  # this filesystem has no create-if-absent mode
        if self.fs.exists(self.path):
            return False
        atomic_write(self.url, doc)
        held = self.read()
        return held is not None and held.token == self.token

    def _remove_if_token(self, token: str) -> None:
        held = self.read()
        if held is not None and held.token == token:
            self.fs.rm(self.path)

    # --------------------------------------------------------------------------------------- protocol
    def acquire(self) -> None:
        check_writable(self.out)
        folder = self.path.rpartition("/")[0]
        missing = []
        while folder and not self.fs.exists(folder):
            missing.append(folder)
            folder = folder.rpartition("/")[0]
        self.fs.makedirs(self.path.rpartition("/")[0], exist_ok=True)
        self._made = missing
        doc = json_bytes(asdict(self._holder()))
        for _ in range(3):
            try:
                created = self._create(doc)
            except FileNotFoundError:
                # A racing job's write probe removed the folder it found missing, after our makedirs.
                self.fs.makedirs(self.path.rpartition("/")[0], exist_ok=True)
                continue
            if created:
                self._held = True
                self._start_heartbeat()
                return
            held = self.read()
            if held is None:
                continue  # released meanwhile: try again
            why = stale_reason(held, self.clock())
            if why is None:
                self._remove_made()
                raise InputError(self.out, "another job is writing this output",
                                 expected=f"one job per output (wait for it, or choose another --out; {self.url})",
                                 found=held.describe(self.clock()))
            self.log(f"taking over the stale lock {self.url}: {why}")
            self._remove_if_token(held.token)
        self._remove_made()
        raise InputError(self.url, "could not take the job lock", expected="the lock after a stale holder left",
                         found="another job took it first")

    def _start_heartbeat(self) -> None:
        def beat() -> None:
            while not self._stop.wait(self.heartbeat_s):
                try:
                    held = self.read()
                    if held is None or held.token != self.token:
                        self.log(f"warning: {self.url} is no longer ours (taken over or removed)")
                        return
                    atomic_write(self.url, json_bytes({**asdict(held), "heartbeat": self.clock()}))
                except (InputError, OSError) as err:  # a missed beat is not fatal; the next one retries
                    self.log(f"warning: job lock heartbeat failed: {err}")

        self._thread = threading.Thread(target=beat, name="hyperlora-lock-heartbeat", daemon=True)
        self._thread.start()

    def _remove_made(self) -> None:
        for made in self._made:  # deepest first
            try:
                if self.fs.exists(made) and not self.fs.ls(made, detail=False):
                    self.fs.rmdir(made)
            except OSError:
                break

    def release(self) -> None:
        if not self._held:
            return
        self._held = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        try:
            self._remove_if_token(self.token)
        except (InputError, OSError) as err:
            self.log(f"warning: could not remove {self.url}: {err}")
        self._remove_made()

    def __enter__(self) -> "OutputLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
