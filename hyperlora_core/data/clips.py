"""Clip libraries to restyle: a folder of ``.npy`` files, a HumanML3D directory, or Parquet clip shards.

Everything goes through ``fsspec``, so a local path and a URL (``memory://``, ``s3://``, ...) read the
same way. Each clip comes out as a :class:`ClipRecord` with float32 ``(T, 263)`` features, whatever
the source stored: joint arrays are converted with :func:`hyperlora_core.motion.joints_to_features`.
Shards of clip-shard schema v1 (``style``, ``style_ref``, features required) and v2 (the pipeline's
output, features optional) both read; a pipeline output folder reads through its ``shards/``, so the
transfer job can restyle what the augment job wrote. :func:`write_clip_shard` writes schema v2.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

import fsspec
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from schemas.clip_shard import (CLIP_SHARD_VERSION, METRIC_COLUMNS, MOTION_COLUMNS, REQUIRED_CLIP_COLUMNS,
                                SCHEMA_VERSION_KEY)

from ..errors import InputError
from ..shards.write import SHARD_DIR, build_shard_table, write_table_atomic
from ..motion import features_to_joints, joints_to_features
from ..motion.skeleton import FEATURE_DIM, FPS, MIN_FRAMES, NUM_JOINTS
from ..arrays import (PROBLEM_MISSING, PROBLEM_SHAPE, PROBLEM_UNREADABLE, check_features, check_joints,
                     classify_clip_array, load_npy, safe_name)
from .report import ReadReport

__all__ = ["ClipRecord", "ClipLibrary", "read_clip_library", "write_clip_shard", "safe_name", "KINDS"]

KINDS = ("npy", "humanml3d", "parquet")
PROBLEM_COLUMNS = "missing columns"
PROBLEM_LENGTH = "length mismatch"
PROBLEM_NULL = "null value"
# Shard columns handed to ClipRecord.meta (v2 names), and the v1 columns renamed to them on read.
_META_COLUMNS = ("clip_id", "job", "prompt_id", "prompt", "style_id", "style_label", "source_id", "variant",
                 "seed") + METRIC_COLUMNS
_V1_NAMES = {"style": "style_label", "style_ref": "style_id"}


@dataclass
class ClipRecord:
    """One clip of a library.

    ``features`` is float32 ``(T, 263)``. ``joints`` is float32 ``(T, 22, 3)`` aligned frame by frame
    with ``features`` when the source stores such joints (HumanML3D ``new_joints``, a shard's
    ``joints`` column), else ``None``; a joints ``.npy`` becomes features only, since its raw
    positions are one frame longer and not canonicalised. ``source`` is the file (and row), ``meta``
    holds the other shard columns under their v2 names (``clip_id``, ``job``, ``prompt_id``,
    ``prompt``, ``style_id``, ``style_label``, ``source_id``, ``variant``, ``seed`` and the metrics;
    a v1 shard's ``style`` and ``style_ref`` become ``style_label`` and ``style_id``); null or NaN
    values are left out. The writer reads the same keys back.
    """

    name: str
    features: np.ndarray
    joints: np.ndarray | None
    source: str
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return int(self.features.shape[0])


class ClipLibrary:
    """An iterable over the clips at ``path_or_url``; ``kind`` is detected unless given.

    Detection: a ``.parquet`` or ``.npy`` file is read alone; a directory with ``new_joint_vecs/`` is
    HumanML3D; else its ``*.parquet`` shards, or those under ``shards/`` (a pipeline output); else its
    ``*.npy`` files. Iterating resets ``report``.
    """

    def __init__(self, path_or_url: str | os.PathLike[str], strict: bool = False, *, kind: str | None = None,
                 min_frames: int = MIN_FRAMES):
        self.url = str(path_or_url)
        self.strict = strict
        self.min_frames = min_frames
        self.fs, self.path = fsspec.core.url_to_fs(self.url)
        self.path = self.path.rstrip("/") or "/"
        self._local = "file" in _protocols(self.fs)
        self.report = ReadReport()
        self.kind, self._files = self._detect(kind)

    def _show(self, path: str) -> str:
        return path if self._local else self.fs.unstrip_protocol(path)

    def _glob(self, sub: str) -> list[str]:
        return sorted(self.fs.glob(f"{self.path}/{sub}"))

    def _detect(self, kind: str | None) -> tuple[str, list[str]]:
        if kind is not None and kind not in KINDS:
            raise InputError("--kind", "unknown library kind", expected=" | ".join(KINDS), found=repr(kind))
        if not self.fs.exists(self.path):
            raise InputError(self.url, PROBLEM_MISSING, expected="a clip file or folder")
        if self.fs.isfile(self.path):
            ext = self.path.rsplit(".", 1)[-1].lower()
            found = {"parquet": "parquet", "npy": "npy"}.get(ext)
            if found is None or kind not in (None, found):
                raise InputError(self.url, "unsupported clip file", expected="a .parquet shard or a .npy array",
                                 found=f"a .{ext} file")
            return found, [self.path]
        if kind in (None, "humanml3d") and self.fs.isdir(f"{self.path}/new_joint_vecs"):
            return "humanml3d", self._glob("new_joint_vecs/*.npy")
        if kind == "humanml3d":
            raise InputError(self.url, "not a HumanML3D directory", expected="a new_joint_vecs/ folder")
        shards, arrays = self._glob("*.parquet"), self._glob("*.npy")
        if not shards and kind in (None, "parquet"):
            shards = self._glob(f"{SHARD_DIR}/*.parquet")
        if kind in (None, "parquet") and shards:
            if arrays:
                self.report.note(f"{len(arrays)} .npy files beside the Parquet shards were not read")
            return "parquet", shards
        if kind in (None, "npy") and arrays:
            return "npy", arrays
        want = {"parquet": "*.parquet shards", "npy": "*.npy arrays"}.get(kind or "", "*.parquet or *.npy files")
        raise InputError(self.url, "no clips found", expected=want, found="none")

    def files(self) -> list[str]:
        """The files that will be read, in order."""
        return [self._show(p) for p in self._files]

    def __iter__(self) -> Iterator[ClipRecord]:
        base, self.report = self.report, ReadReport()
        self.report.notes.extend(base.notes)
        read = self._read_shard if self.kind == "parquet" else self._read_npy
        for path in self._files:
            yield from read(path)

    # ---- .npy files ------------------------------------------------------------------------
    def _open_npy(self, path: str) -> np.ndarray:
        with self.fs.open(path, "rb") as f:
            return load_npy(f, source=self._show(path))

    def _read_npy(self, path: str) -> Iterator[ClipRecord]:
        source = self._show(path)
        name = path.rsplit("/", 1)[-1][: -len(".npy")]
        try:
            arr = self._open_npy(path)
            joints = None
            if self.kind == "humanml3d":
                features = check_features(arr, source, min_frames=self.min_frames)
                joints = self._humanml3d_joints(name, len(features))
            elif classify_clip_array(arr, source) == "features":
                features = check_features(arr, source, min_frames=self.min_frames)
            else:
                # The conversion drops a frame, so the joints need one more than the features.
                raw = check_joints(arr, source, min_frames=self.min_frames + 1)
                try:
                    features = check_features(joints_to_features(raw), source, min_frames=self.min_frames)
                except ValueError as exc:
                    if isinstance(exc, InputError):
                        raise
                    raise InputError(source, "joints could not be converted", found=str(exc)) from None
        except InputError as err:
            self.report.problem(err, self.strict)
            return
        self.report.loaded += 1
        yield ClipRecord(name, features, joints, source)

    def _humanml3d_joints(self, name: str, length: int) -> np.ndarray | None:
        path = f"{self.path}/new_joints/{name}.npy"
        if not self.fs.isfile(path):
            return None
        joints = check_joints(self._open_npy(path), self._show(path), min_frames=0)
        if len(joints) != length:
            raise InputError(self._show(path), PROBLEM_SHAPE, expected=f"{length} frames like its feature file",
                             found=f"{len(joints)}")
        return joints

    # ---- Parquet shards --------------------------------------------------------------------
    def _read_shard(self, path: str) -> Iterator[ClipRecord]:
        source = self._show(path)
        with self.fs.open(path, "rb") as f:
            try:
                pf = pq.ParquetFile(f, page_checksum_verification=True)
                schema = pf.schema_arrow
            except (pa.ArrowException, OSError) as exc:
                self.report.problem(InputError(source, PROBLEM_UNREADABLE, expected="a Parquet file",
                                               found=str(exc)), self.strict)
                return
            problem = _schema_problem(schema, source)
            if problem is not None:
                self.report.problem(problem, self.strict)
                return
            version = (schema.metadata or {}).get(SCHEMA_VERSION_KEY)
            if version is not None and version.isdigit() and int(version) > CLIP_SHARD_VERSION:
                self.report.note(f"{source} was written with clip-shard schema v{int(version)}; "
                                 f"this reader knows v{CLIP_SHARD_VERSION}")
            columns = [c for c in ("name", "length", "features", "joints") + _META_COLUMNS + tuple(_V1_NAMES)
                       if c in schema.names]
            row = 0
            for batch in pf.iter_batches(columns=columns, batch_size=256):
                cols = {name: batch.column(name) for name in columns}
                for i in range(batch.num_rows):
                    try:
                        record = self._row(cols, i, f"{source}, row {row}")
                    except InputError as err:
                        self.report.problem(err, self.strict)
                    else:
                        self.report.loaded += 1
                        yield record
                    row += 1

    def _row(self, cols: dict[str, pa.Array], i: int, where: str) -> ClipRecord:
        for column in ("name", "length"):
            if not cols[column][i].is_valid:
                raise InputError(where, PROBLEM_NULL, field=column, expected="a value", found="null")
        name, length = cols["name"][i].as_py(), cols["length"][i].as_py()
        present = [c for c in MOTION_COLUMNS if c in cols and cols[c][i].is_valid]
        if not present:
            raise InputError(where, PROBLEM_NULL, field=" or ".join(c for c in MOTION_COLUMNS if c in cols),
                             expected="a value", found="null")
        joints = self._flat(cols, "joints", i, where, name, length, (NUM_JOINTS, 3)) if "joints" in present else None
        if "features" in present:
            flat = self._flat(cols, "features", i, where, name, length, (FEATURE_DIM,))
            features = check_features(flat, where, min_frames=self.min_frames)
            if joints is not None:
                joints = check_joints(joints, where, min_frames=0)
        else:
            # A v2 row without its optional features: convert the joints as for a joints .npy; the
            # conversion drops a frame, so the joints no longer align and are not kept.
            joints = check_joints(joints, where, min_frames=self.min_frames + 1)
            try:
                features = check_features(joints_to_features(joints), where, min_frames=self.min_frames)
            except ValueError as exc:
                if isinstance(exc, InputError):
                    raise
                raise InputError(where, "joints could not be converted", found=str(exc)) from None
            joints = None
        meta = {_V1_NAMES.get(c, c): cols[c][i].as_py() for c in tuple(_V1_NAMES) + _META_COLUMNS if c in cols}
        meta = {k: v for k, v in meta.items() if v is not None and not (isinstance(v, float) and np.isnan(v))}
        return ClipRecord(name, features, joints, where, meta)

    @staticmethod
    def _flat(cols: dict[str, pa.Array], column: str, i: int, where: str, name: str, length: int,
              frame_shape: tuple[int, ...]) -> np.ndarray:
        flat = cols[column][i].values.to_numpy(zero_copy_only=False)
        per = int(np.prod(frame_shape))
        if length < 1 or flat.size != length * per:
            raise InputError(where, PROBLEM_LENGTH, field=f"{column} of {name!r}",
                             expected=f"length*{per} = {max(length, 0) * per} values", found=f"{flat.size}")
        return flat.reshape((length,) + frame_shape)


def _protocols(fs: fsspec.AbstractFileSystem) -> tuple[str, ...]:
    proto = fs.protocol
    return (proto,) if isinstance(proto, str) else tuple(proto)


def _schema_problem(schema: pa.Schema, source: str) -> InputError | None:
    absent = [c for c in REQUIRED_CLIP_COLUMNS if c not in schema.names]
    if not any(c in schema.names for c in MOTION_COLUMNS):
        absent.append(" or ".join(MOTION_COLUMNS))
    if absent:
        return InputError(source, PROBLEM_COLUMNS,
                          expected=", ".join(REQUIRED_CLIP_COLUMNS) + " and one of " + ", ".join(MOTION_COLUMNS),
                          found="no " + ", ".join(absent))
    for column in MOTION_COLUMNS:
        if column not in schema.names:
            continue
        typ = schema.field(column).type
        if not (pa.types.is_list(typ) or pa.types.is_large_list(typ)) or not pa.types.is_floating(typ.value_type):
            return InputError(source, "wrong column type", field=column, expected="list<float32>", found=str(typ))
    if not pa.types.is_integer(schema.field("length").type):
        return InputError(source, "wrong column type", field="length", expected="int32",
                          found=str(schema.field("length").type))
    return None


def read_clip_library(path_or_url: str | os.PathLike[str], strict: bool = False, *, kind: str | None = None,
                      min_frames: int = MIN_FRAMES) -> ClipLibrary:
    """Open a clip library for reading; iterate the result for :class:`ClipRecord` s.

    ``kind`` forces ``"npy"``, ``"humanml3d"`` or ``"parquet"`` instead of detecting it. Bad files
    and rows are recorded in the library's ``report`` (or raised when ``strict``), see
    :mod:`hyperlora_core.data.report`. Reading is lazy: files are opened while iterating.
    """
    return ClipLibrary(path_or_url, strict, kind=kind, min_frames=min_frames)


def _v2_meta(meta: dict[str, Any]) -> dict[str, Any]:
    """``meta`` with v1 keys renamed to their v2 names (a v2 key present as well wins)."""
    renamed = {_V1_NAMES[k]: v for k, v in meta.items() if k in _V1_NAMES}
    renamed.update({k: v for k, v in meta.items() if k not in _V1_NAMES})
    return renamed


def _shard_row(rec: ClipRecord, i: int, features: np.ndarray, joints: np.ndarray | None) -> dict[str, Any]:
    meta = _v2_meta(rec.meta)

    def get(key: str, default: Any) -> Any:
        value = meta.get(key)
        return default if value is None else value

    name = safe_name(rec.name)
    row = {
        "clip_id": get("clip_id", i), "name": name, "job": get("job", "augment"), "prompt_id": get("prompt_id", name),
        "prompt": get("prompt", ""), "style_id": meta.get("style_id"), "style_label": meta.get("style_label"),
        "source_id": meta.get("source_id"), "variant": get("variant", 0), "seed": get("seed", -1),
        "length": len(features), "fps": get("fps", float(FPS)), "style_embedding": meta.get("style_embedding"),
        "generated_style_embedding": get("generated_style_embedding", np.empty(0, np.float32)),
        # v2 always stores joints; a features-only record gets the joints its features describe.
        "joints": features_to_joints(features) if joints is None else joints,
        "features": features, "sampler": get("sampler", "{}"), "model_hash": get("model_hash", ""),
    }
    for metric in METRIC_COLUMNS:
        # Metrics not given are unknown (NaN), not computed here: the writer only stores clips.
        row[metric] = meta.get(metric) if metric == "style_similarity" else get(metric, float("nan"))
    return row


def write_clip_shard(records: Iterable[ClipRecord], path_or_url: str | os.PathLike[str]) -> str:
    """Write ``records`` as one Parquet file in :data:`schemas.CLIP_SHARD_SCHEMA` (v3); return where.

    Features must be finite ``(T, 263)``, joints ``(T, 22, 3)`` with the same ``T`` or None (then
    they are recovered from the features), else ``InputError`` naming the record. The other columns
    come from ``record.meta`` (v2 names, or v1 ``style``/``style_ref``) or defaults: ``clip_id`` the
    record's position, ``job`` "augment", ``prompt_id`` the name, ``prompt`` "", ``variant`` 0,
    ``seed`` -1, ``fps`` 20, empty generated embedding, ``sampler`` "{}", ``model_hash`` "", metrics
    NaN (``style_similarity`` null). Names are made file-safe with :func:`safe_name`. The file is
    written atomically; parent folders are created as needed.
    """
    url = str(path_or_url)
    rows = []
    for i, rec in enumerate(records):
        where = f"record {i} ({rec.name!r})"
        features = check_features(rec.features, where, min_frames=1)
        joints = None
        if rec.joints is not None:
            joints = check_joints(rec.joints, where, min_frames=1)
            if len(joints) != len(features):
                raise InputError(where, PROBLEM_SHAPE, field="joints",
                                 expected=f"{len(features)} frames like its features", found=f"{len(joints)}")
        rows.append(_shard_row(rec, i, features, joints))
    return write_table_atomic(build_shard_table(rows), url)
