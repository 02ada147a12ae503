"""Export a run's shards for tools that do not read Parquet (docs/design.md §5).

``humanml3d``: a drop-in HumanML3D folder for existing training code —

    DIR/new_joint_vecs/<name>.npy   (T, 263) float32 features
    DIR/new_joints/<name>.npy       (T, 22, 3) float32 joint positions
    DIR/texts/<name>.txt            one ``caption#tokens#0.0#0.0`` line (the clip's prompt)
    DIR/Mean.npy, DIR/Std.npy       over the exported train split (Std grouped per feature block, as
                                    the released HumanML3D Std.npy is)
    DIR/{all,train,val,test}.txt    names; the split is a stable hash of the clip id (80 / 5 / 15 %)
    DIR/styles.txt                  ``<name> <style label>`` ("-" for unstylized rows)
    DIR/mapping.csv                 clip_id, name and the row's ids, one line per clip

``npz``: ``DIR/<name>.npz`` per clip with ``joints``, ``features`` and ``meta`` (a JSON string of the
row's ids, prompt, style, seed and metrics), plus ``mapping.csv``.

``bvh``: ``DIR/<name>.bvh`` per clip, the joints on the SMPL-22 skeleton (metres, degrees, ``Frame Time``
1 / fps), plus ``mapping.csv``. Rotations are solved from the joints (:mod:`hyperlora_core.motion.bvh`
says why and how); a BVH cannot hold bone lengths that change over a clip, so the report names the
largest joint error (:func:`~hyperlora_core.motion.bvh.max_error`; measured max 2.3e-6 m on rigid
HumanML3D clips, max 10.2 cm / mean 9 mm on the embedded model's clips, whose bone lengths wobble).

File names are the rows' ``name`` made file-safe (:func:`~hyperlora_core.data.safe_name`); two rows that
would share a file name are refused before anything is written. Rows without stored features (a
``--no-write-features`` run) get them recomputed from the joints. Tokens are the caption's lower-case
words tagged ``/OTHER``: HumanML3D's readers need the field; a POS tagger is not a dependency here.
"""
from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..data import safe_name
from ..data.corpus.writer import grouped_std
from ..errors import InputError
from ..fileio import atomic_write, npy_bytes, npz_bytes, write_text
from ..motion import bvh, joints_to_features
from ..progress import Progress
from .plan import stable_int
from ..shards.read import ShardArrays, read_output

__all__ = ["FORMATS", "ExportReport", "export_run"]

FORMATS = ("humanml3d", "npz", "bvh")
SPLITS = (("train", 80), ("val", 5), ("test", 15))  # percent, HumanML3D's proportions
_WORD = re.compile(r"[a-z0-9']+")


@dataclass
class ExportReport:
    out: str
    format: str
    clips: int
    splits: dict[str, int] = field(default_factory=dict)
    recomputed_features: int = 0
    outside_humanml3d_lengths: int = 0  # clips a HumanML3D reader skips (fewer than 40 or 200+ frames)
    bvh_max_error: float | None = None  # metres: the largest joint error of the written BVH skeletons

    def summary(self) -> str:
        parts = [f"{self.clips} clips as {self.format} in {self.out}"]
        if self.splits:
            parts.append("splits " + ", ".join(f"{k} {v}" for k, v in self.splits.items()))
        if self.recomputed_features:
            parts.append(f"features recomputed from joints for {self.recomputed_features}")
        if self.outside_humanml3d_lengths:
            parts.append(f"{self.outside_humanml3d_lengths} clips outside 40-199 frames (HumanML3D readers skip them)")
        if self.bvh_max_error is not None:
            parts.append(f"BVH joint error up to {self.bvh_max_error * 1000:.2f} mm")
        return "; ".join(parts)


def _tokens(caption: str) -> str:
    return " ".join(f"{w}/OTHER" for w in _WORD.findall(caption.lower()))


def split_of(clip_id: int) -> str:
    """train / val / test from a stable hash of the clip id: the same clip lands in the same split on
    every export, whatever else the run holds."""
    r = stable_int("split", int(clip_id)) % 100
    for name, share in SPLITS:
        if r < share:
            return name
        r -= share
    return SPLITS[-1][0]


def _file_names(arrays: ShardArrays, source: str) -> list[str]:
    names = [safe_name(n) for n in arrays.names]
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen:
            raise InputError(source, "two clips would be written to one file", field="name",
                             expected="distinct file-safe clip names",
                             found=f"{arrays.names[seen[n]]!r} and {arrays.names[i]!r} both become {n!r}")
        seen[n] = i
    return names


def _features(arrays: ShardArrays, i: int) -> tuple[np.ndarray, bool]:
    f = arrays.features[i]
    if f is not None:
        return np.asarray(f, dtype=np.float32), False
    return joints_to_features(arrays.joints[i]).astype(np.float32), True


def _mapping(arrays: ShardArrays, names: list[str], splits: list[str] | None) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["clip_id", "file", "split", "job", "prompt_id", "style_id", "style_label", "source_id",
                "variant", "seed", "frames"])
    for i, n in enumerate(names):
        w.writerow([int(arrays.clip_id[i]), n, splits[i] if splits else "", arrays.jobs[i], arrays.prompt_ids[i],
                    arrays.style_ids[i] or "", arrays.style_labels[i] or "", arrays.source_ids[i] or "",
                    int(arrays.variants[i]), int(arrays.seeds[i]), int(arrays.lengths[i])])
    return buf.getvalue()


def _meta(arrays: ShardArrays, i: int) -> str:
    metrics = {k: (None if np.isnan(v[i]) else float(v[i])) for k, v in arrays.metrics.items()}
    return json.dumps({
        "clip_id": int(arrays.clip_id[i]), "name": arrays.names[i], "job": arrays.jobs[i],
        "prompt_id": arrays.prompt_ids[i], "prompt": arrays.prompts[i], "style_id": arrays.style_ids[i],
        "style_label": arrays.style_labels[i], "source_id": arrays.source_ids[i],
        "variant": int(arrays.variants[i]), "seed": int(arrays.seeds[i]), "fps": float(arrays.fps[i]),
        "model_hash": arrays.model_hash[i], "metrics": metrics,
    })


def _counted(names: list[str], fmt: str):
    """(index, name) pairs, counted on a progress bar or periodic lines (docs/design.md §5)."""
    with Progress(len(names), f"export {fmt}", "clips") as progress:
        for i, n in enumerate(names):
            yield i, n
            progress.update(1)


def export_run(out: str, directory: str | Path, fmt: str = "humanml3d",
               log: Callable[[str], None] = lambda _: None) -> ExportReport:
    """Write every clip of the run ``out`` (a folder or fsspec URL with ``shards/``) to ``directory``."""
    if fmt not in FORMATS:
        raise InputError("--format", "unknown export format", expected=" or ".join(FORMATS), found=repr(fmt))
    arrays = read_output(out)
    if len(arrays) == 0:
        raise InputError(str(out), "no clips to export", expected="a run with finished shards", found="none")
    names = _file_names(arrays, str(out))
    d = Path(directory)
    report = ExportReport(str(d), fmt, len(arrays))
    if fmt == "npz":
        d.mkdir(parents=True, exist_ok=True)
        for i, n in _counted(names, fmt):
            feats, redone = _features(arrays, i)
            report.recomputed_features += redone
            atomic_write(d / f"{n}.npz", npz_bytes(joints=arrays.joints[i].astype(np.float32), features=feats,
                                                   meta=np.array(_meta(arrays, i))))
        write_text(d / "mapping.csv", _mapping(arrays, names, None))
        log(report.summary())
        return report
    if fmt == "bvh":
        d.mkdir(parents=True, exist_ok=True)
        report.bvh_max_error = 0.0
        for i, n in _counted(names, fmt):
            motion = bvh.solve(arrays.joints[i])
            report.bvh_max_error = max(report.bvh_max_error, bvh.max_error(arrays.joints[i], motion))
            write_text(d / f"{n}.bvh", bvh.to_bvh(arrays.joints[i], fps=float(arrays.fps[i]), motion=motion))
        write_text(d / "mapping.csv", _mapping(arrays, names, None))
        log(report.summary())
        return report

    for sub in ("new_joint_vecs", "new_joints", "texts"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    splits = [split_of(c) for c in arrays.clip_id]
    train_feats = []
    for i, n in _counted(names, fmt):
        feats, redone = _features(arrays, i)
        report.recomputed_features += redone
        report.outside_humanml3d_lengths += not 40 <= len(feats) < 200
        atomic_write(d / "new_joint_vecs" / f"{n}.npy", npy_bytes(feats))
        atomic_write(d / "new_joints" / f"{n}.npy", npy_bytes(arrays.joints[i].astype(np.float32)))
        caption = " ".join(arrays.prompts[i].split())  # one line: a newline would start a second caption
        write_text(d / "texts" / f"{n}.txt", f"{caption}#{_tokens(caption)}#0.0#0.0\n")
        if splits[i] == "train":
            train_feats.append(feats)
    stats = np.concatenate(train_feats or [_features(arrays, i)[0] for i in range(len(arrays))])
    atomic_write(d / "Mean.npy", npy_bytes(stats.mean(axis=0).astype(np.float32)))
    atomic_write(d / "Std.npy", npy_bytes(grouped_std(stats.std(axis=0)).astype(np.float32)))
    for name, _ in SPLITS:
        members = [n for n, s in zip(names, splits) if s == name]
        report.splits[name] = len(members)
        write_text(d / f"{name}.txt", "".join(f"{n}\n" for n in members))
    write_text(d / "all.txt", "".join(f"{n}\n" for n in names))
    write_text(d / "styles.txt", "".join(f"{n} {arrays.style_labels[i] or '-'}\n" for i, n in enumerate(names)))
    write_text(d / "mapping.csv", _mapping(arrays, names, splits))
    log(report.summary())
    return report
