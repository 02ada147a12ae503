"""The run manifest (``manifest.json`` at the top of an output), v1, and its check.

A job writes it when it finishes, so a reader can tell what produced a dataset and how fast:

- ``schema_version`` (int): the version of this manifest layout (:data:`MANIFEST_VERSION`); the
  shards carry their own version in their Parquet metadata;
- ``job`` (str): ``"augment"`` or ``"transfer"``;
- ``config`` (object): the resolved job configuration;
- ``model_hash`` (str): content hash of the model weights;
- ``code_version`` (str): the project version (and commit, when known);
- ``counts`` (object): ``planned``, ``written``, ``errors``, ``shards``, ``shards_skipped`` (ints:
  clips planned, rows written, error rows, shards planned, shards a rerun found finished);
- ``timings`` (object): seconds per phase;
- ``clips_per_s`` (number, or null when the run sampled nothing, e.g. a rerun that found every shard
  finished): rows written per second of sampling.

Other keys (``manifest_version``, start and end times, ...) are allowed and not checked.
"""
from __future__ import annotations

from typing import Any

MANIFEST_VERSION = 1
MANIFEST_COUNTS = ("planned", "written", "errors", "shards", "shards_skipped")

# key -> (accepted types, how the error message says it); bool is refused where a number is due.
_REQUIRED: dict[str, tuple[tuple[type, ...], str]] = {
    "schema_version": ((int,), "an integer"),
    "job": ((str,), "a string"),
    "config": ((dict,), "an object"),
    "model_hash": ((str,), "a string"),
    "code_version": ((str,), "a string"),
    "counts": ((dict,), "an object"),
    "timings": ((dict,), "an object"),
    "clips_per_s": ((int, float, type(None)), "a number or null"),
}


def _type_name(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), type(value).__name__)


def _check(value: Any, types: tuple[type, ...], want: str, key: str) -> dict[str, str] | None:
    if isinstance(value, bool) or not isinstance(value, types):
        return {"problem": "wrong manifest value", "field": key, "expected": want, "found": _type_name(value)}
    return None


def manifest_problem(d: Any) -> dict[str, str | None] | None:
    """The first thing wrong with manifest ``d`` — ``{"problem", "field", "expected", "found"}`` — or None.

    (Plain data, so this package imports nothing of the project; ``hyperlora_core.shards.check_manifest``
    turns it into an error naming the file.)
    """
    if not isinstance(d, dict):
        return {"problem": "not a manifest", "field": None, "expected": "a JSON object", "found": _type_name(d)}
    for key, (types, want) in _REQUIRED.items():
        if key not in d:
            return {"problem": "missing manifest key", "field": key, "expected": want, "found": "nothing"}
        bad = _check(d[key], types, want, key)
        if bad:
            return bad
    for key in MANIFEST_COUNTS:
        if key not in d["counts"]:
            return {"problem": "missing manifest key", "field": f"counts.{key}", "expected": "an integer",
                    "found": "nothing"}
        bad = _check(d["counts"][key], (int,), "an integer", f"counts.{key}")
        if bad:
            return bad
    return None
