"""A failure a user can cause is worded as one line: the wrapped InputError or OSError, with what to do."""
from __future__ import annotations

import errno

from hyperlora_core.errors import InputError
from hyperlora_core.failures import chain, describe


class RayLikeTaskError(Exception):
    """Ray's task errors carry the worker's exception as ``.cause`` (no __cause__ across processes)."""

    def __init__(self, cause):
        super().__init__("task failed: 60 lines of remote traceback ...")
        self.cause = cause


def _raised(make):
    try:
        make()
    except BaseException as exc:  # noqa: BLE001
        return exc
    raise AssertionError("nothing raised")


def test_a_full_disk_inside_a_ray_task_becomes_one_line_naming_the_file_and_what_to_do():
    full = OSError(errno.ENOSPC, "No space left on device", "/data/out/shards/.shard-000003.parquet.tmp-1")

    def actor():
        raise RayLikeTaskError(full)

    def driver():
        try:
            actor()
        except RayLikeTaskError as e:
            raise RuntimeError("Ray Data: map_batches failed") from e

    line, code = describe(_raised(driver))
    assert code == 1
    assert line == ("error: No space left on device writing or reading /data/out/shards/.shard-000003.parquet.tmp-1 "
                    "(ENOSPC; the disk is full: free space (or choose another --out / --cache) and rerun; "
                    "finished shards are kept)")


def test_an_input_error_wins_over_the_wrappers_and_keeps_status_2():
    bad = InputError("styles/x.npy", "not finite", expected="finite features", found="NaN at frame 3")
    wrapped = RuntimeError("Ray Data: map_batches failed")
    wrapped.__cause__ = RayLikeTaskError(bad)
    line, code = describe(wrapped)
    assert (line, code) == (f"error: {bad}", 2)


def test_a_write_error_pickled_across_processes_still_gets_the_disk_full_hint():
    # atomic_write words the OSError into the InputError's text; Ray's pickling drops the errno itself.
    bad = InputError("/d/out/shards/shard-000001.parquet", "cannot write", expected="a writable location",
                     found="OSError: [Errno 28] No space left on device")
    line, code = describe(RayLikeTaskError(bad))
    assert code == 1 and line.startswith(f"error: {bad} (the disk is full")


def test_anything_else_is_an_internal_error_that_asks_for_the_traceback():
    line, code = describe(ZeroDivisionError("division by zero"))
    assert code == 1 and line.startswith("error: internal error: ZeroDivisionError: division by zero (a bug")


def test_chain_visits_each_wrapped_error_once_even_in_a_cycle():
    a, b = ValueError("a"), KeyError("b")
    a.__context__, b.__context__ = b, a
    assert [type(e) for e in chain(a)] == [ValueError, KeyError]
