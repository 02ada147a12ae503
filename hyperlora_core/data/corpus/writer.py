"""Write the embedded corpus: a HumanML3D-layout dataset and a 100STYLE (SMooDi-layout) style set.

Layout under ``out_dir``::

    corpus.json                               seed, counts, styles, actions, content-code mapping, frames,
                                              version; written last: it marks a complete corpus
    humanml3d/new_joint_vecs/<id>.npy         (T, 263) float32 features, 40 <= T <= 195
    humanml3d/new_joints/<id>.npy             (T, 22, 3) float32 joints recovered from them (as HumanML3D does)
    humanml3d/texts/<id>.txt                  3 lines ``caption#tokens#0.0#0.0``
    humanml3d/Mean.npy, Std.npy               (263,) float32 over the training split
    humanml3d/{train,val,test,all}.txt        6-digit ids; ``M<id>`` are left/right mirrored copies
    100style/new_joint_vecs/<id>.npy          (T, 263) float64, 199 <= T <= 399 (longer than 196)
    100style/100STYLE_name_dict_Filter.txt    ``<id> <Style>_<CODE>_<NN>.bvh <label>`` lines
    100style/100style_smoodi.json             style -> ids
    100style/10content_smoodi.json            content code (BR BW FR FW ID SR SW TR1) -> ids
    100style/unseen_styles.txt                the styles kept out of training, one a line

Content clips are neutral-style people (the neutral style's natural variation); style clips cycle
through the styles, and within a style through the eight content codes. Every clip, its split and
its mirroring depend only on (seed, index), so a corpus with more clips extends a smaller one, and
the same arguments give byte-identical files. Std is averaged within feature groups like the
released HumanML3D ``Std.npy`` (root yaw velocity, root velocity, root height, positions,
rotations, velocities, contacts) and floored at ``STD_FLOOR``.

Content ids are the clip index (``000123``); style ids are ``(style index + 1) * 10000 + n`` for the
style's n-th clip. The features come from the same processing as real data, quirks included: where
a clip's smoothed facing crosses -z (circles, turn-arounds; about 4 % of content clips) the root
quaternion changes sign and one frame's yaw velocity is wrong, so the recovered path bends there.
``new_joints`` are recovered from the features, so the two files agree as they do in HumanML3D.

The folder appears whole or not at all. Everything is written into a sibling
``<out>.tmp-<host>-<pid>-<random>`` (same parent, so the same filesystem) with ``corpus.json`` last,
the completion marker, and the sibling is then renamed onto ``out`` in one ``os.rename``. A writer
killed midway leaves only its temporary folder, which the next writer removes once that pid is no
longer alive (a live writer's is left alone). Of two writers racing for one ``out``, the second
rename fails; that writer discards its copy and uses the winner's, which has the same bytes when
the arguments are the same. An ``out`` that already holds a complete corpus of the same arguments is
used as it is; one of other arguments, or a non-empty folder without ``corpus.json`` (other files,
or a corpus half-written by a version of this writer that wrote in place), is refused, never mixed.
Worker processes die with the writer (:mod:`.pool`).
"""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
import socket
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...fileio import atomic_write, npy_bytes, write_text
from ...motion.features import joints_to_features
from ...motion.mirror import mirror_joints
from ...motion.recover import features_to_joints
from ...motion.skeleton import FEATURE_DIM, FPS, FEATURE_SLICES
from .actions import ACTION_NAMES, CODE_ACTIONS, CONTENT_CODES
from .captions import caption_line, mirror_caption
from .generate import CONTENT_STREAM, STYLE_STREAM, clip_seed, generate_clip
from .pool import run_jobs
from .styles import STYLE_LABELS, STYLE_NAMES, UNSEEN_STYLES

CORPUS_VERSION = "1.0"
DEFAULT_CLIPS = 1200
DEFAULT_STYLE_CLIPS = len(STYLE_NAMES) * 16
STYLE_FRAMES = (200, 400)
SPLIT_SHARES = (("train", 0.80), ("val", 0.05), ("test", 0.15))
MIRROR_FRACTION = 0.1
STD_FLOOR = 1e-3
_SPLIT_STREAM, _LENGTH_STREAM = 2, 3
MARKER = "corpus.json"  # written last: a folder with it is a complete corpus
TMP_TAG = ".tmp-"  # <out>.tmp-<host>-<pid>-<random>: a writer's unfinished copy, beside out
GENERATOR = "hyperlora_core.data.corpus"


@dataclass
class CorpusSummary:
    """What ``write_corpus`` wrote, and how long it took."""

    out_dir: str
    seed: int
    n_clips: int
    n_mirrored: int
    n_style_clips: int
    splits: dict = field(default_factory=dict)
    actions: dict = field(default_factory=dict)
    styles: dict = field(default_factory=dict)
    frames: int = 0
    seconds: float = 0.0
    reused: bool = False  # True: out already held this corpus (or another writer finished it first)

    def to_dict(self) -> dict:
        return asdict(self)


def _uniform(seed: int, stream: int, index: int) -> np.ndarray:
    return np.random.Generator(np.random.PCG64(clip_seed(seed, stream, index))).random(2)


def content_plan(seed: int, index: int, mirror_fraction: float = MIRROR_FRACTION) -> tuple[str, str, bool]:
    """(action, split, mirrored?) of content clip ``index``: actions cycle, the rest is a seeded draw."""
    u_split, u_mirror = _uniform(seed, _SPLIT_STREAM, index)
    edge, split = 0.0, SPLIT_SHARES[-1][0]
    for name, share in SPLIT_SHARES:
        edge += share
        if u_split < edge:
            split = name
            break
    return ACTION_NAMES[index % len(ACTION_NAMES)], split, bool(u_mirror < mirror_fraction)


def style_plan(seed: int, index: int) -> dict:
    """Style, content code, action, repeat number, label, id and length of style clip ``index``."""
    n_styles, n_codes = len(STYLE_NAMES), len(CONTENT_CODES)
    style, j = STYLE_NAMES[index % n_styles], index // n_styles
    code = CONTENT_CODES[j % n_codes]
    choices = CODE_ACTIONS[code]
    take = j // n_codes
    lo, hi = STYLE_FRAMES
    length = int(np.random.Generator(np.random.PCG64(clip_seed(seed, _LENGTH_STREAM, index))).integers(lo, hi + 1))
    return {"style": style, "code": code, "action": choices[take % len(choices)], "take": take,
            "label": STYLE_LABELS[style], "id": f"{(index % n_styles + 1) * 10000 + j:06d}", "frames": length}


def _save(path: Path, array: np.ndarray) -> None:
    atomic_write(path, npy_bytes(array))


def _write_text(path: Path, lines: list[str]) -> None:
    write_text(path, "".join(line + "\n" for line in lines))


def _content_job(args: tuple) -> dict:
    """Generate and write content clip ``index`` (and its mirror); returns its record and train sums."""
    root, seed, index, mirror_fraction = args
    root = Path(root)
    action, split, mirrored = content_plan(seed, index, mirror_fraction)
    clip = generate_clip(action, "Neutral", clip_seed(seed, CONTENT_STREAM, index))
    cid = f"{index:06d}"
    # Features are computed from the raw joints (joints_to_features canonicalises them), and the
    # mirror is made from the raw joints too, as HumanML3D mirrors before processing.
    items = [(cid, clip.raw, clip.captions)]
    if mirrored:
        items.append(("M" + cid, mirror_joints(clip.raw), [mirror_caption(c) for c in clip.captions]))
    sums = np.zeros((3, FEATURE_DIM))
    for name, joints, captions in items:
        feats = joints_to_features(joints)
        # As in HumanML3D, new_joints are the joints recovered from the features (one frame fewer
        # than the motion), so the two files have the same length and agree exactly.
        _save(root / "new_joints" / f"{name}.npy", features_to_joints(feats))
        _save(root / "new_joint_vecs" / f"{name}.npy", feats)
        _write_text(root / "texts" / f"{name}.txt", [caption_line(c) for c in captions])
        f64 = feats.astype(np.float64)
        sums += np.stack([np.full(FEATURE_DIM, len(f64)), f64.sum(0), (f64**2).sum(0)])
    return {"ids": [name for name, _, _ in items], "split": split, "action": action,
            "frames": int(sum(len(j) - 1 for _, j, _ in items)), "sums": sums}


def _style_job(args: tuple) -> dict:
    root, seed, index = args
    plan = style_plan(seed, index)
    clip = generate_clip(plan["action"], plan["style"], clip_seed(seed, STYLE_STREAM, index), n_frames=plan["frames"])
    feats = joints_to_features(clip.raw).astype(np.float64)
    _save(Path(root) / "new_joint_vecs" / f"{plan['id']}.npy", feats)
    return {**plan, "frames": len(feats)}


def grouped_std(std: np.ndarray) -> np.ndarray:
    """Average the per-dimension std within each feature group, as the released HumanML3D Std.npy does."""
    out = std.copy()
    for sl in FEATURE_SLICES.values():
        out[sl] = std[sl].mean()
    return np.maximum(out, STD_FLOOR)


def _statistics(records: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    train = [r["sums"] for r in records if r["split"] == "train"] or [r["sums"] for r in records]
    n, s1, s2 = np.sum(train, axis=0)
    mean = s1 / n
    var = np.maximum(s2 / n - mean**2, 0.0)
    return mean.astype(np.float32), grouped_std(np.sqrt(var)).astype(np.float32)


def _write_humanml3d(root: Path, seed: int, n_clips: int, mirror_fraction: float, workers: int) -> list[dict]:
    for sub in ("new_joints", "new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    records = run_jobs([(str(root), seed, k, mirror_fraction) for k in range(n_clips)], _content_job, workers)
    mean, std = _statistics(records)
    _save(root / "Mean.npy", mean)
    _save(root / "Std.npy", std)
    for split, _ in SPLIT_SHARES:
        _write_text(root / f"{split}.txt", [i for r in records if r["split"] == split for i in r["ids"]])
    _write_text(root / "all.txt", [i for r in records for i in r["ids"]])
    return records


def _write_100style(root: Path, seed: int, n_style_clips: int, workers: int) -> list[dict]:
    (root / "new_joint_vecs").mkdir(parents=True, exist_ok=True)
    plans = run_jobs([(str(root), seed, k) for k in range(n_style_clips)], _style_job, workers)
    plans = sorted(plans, key=lambda p: p["id"])
    _write_text(root / "100STYLE_name_dict_Filter.txt",
                [f"{p['id']} {p['style']}_{p['code']}_{p['take']:02d}.bvh {p['label']}" for p in plans])
    by_style = {s: [p["id"] for p in plans if p["style"] == s] for s in STYLE_NAMES}
    by_code = {c: [p["id"] for p in plans if p["code"] == c] for c in CONTENT_CODES}
    write_text(root / "100style_smoodi.json", json.dumps({k: v for k, v in by_style.items() if v}, indent=1) + "\n")
    write_text(root / "10content_smoodi.json", json.dumps(by_code, indent=1) + "\n")
    _write_text(root / "unseen_styles.txt", list(UNSEEN_STYLES))
    return plans


def default_workers(total_clips: int) -> int:
    """Processes worth starting: one for small corpora, else one per CPU (at most 8)."""
    if total_clips < 300:
        return 1
    return max(1, min(8, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))


def _host() -> str:
    """This machine's name as it appears in temporary folder names (pids only mean something on one host)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", socket.gethostname()) or "host"


def temporary_folder(out: Path) -> Path:
    """A fresh name for this process's unfinished copy of ``out``: a sibling, so that the final
    rename stays on one filesystem."""
    return out.parent / f"{out.name}{TMP_TAG}{_host()}-{os.getpid()}-{uuid.uuid4().hex[:12]}"


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a killed writer nobody has reaped yet)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc (or it just ended): trust kill(0)
    return stat.rpartition(")")[2].split()[:1] not in (["Z"], ["X"])


def remove_stale_temporaries(out: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary copies of ``out`` whose writer, on this host, is no longer alive; return them.

    A live writer's copy, and every copy made on another host (its pid means nothing here), is left alone.
    """
    out = Path(os.path.realpath(out))
    prefix = out.name + TMP_TAG
    removed = []
    try:
        siblings = list(os.scandir(out.parent))
    except OSError:
        return removed
    for entry in siblings:
        if not entry.name.startswith(prefix):
            continue
        host, _, rest = entry.name[len(prefix):].rpartition("-")[0].rpartition("-")
        if host != _host() or not rest.isdigit() or _pid_alive(int(rest)):
            continue
        shutil.rmtree(entry.path, ignore_errors=True)
        if not os.path.lexists(entry.path):
            removed.append(Path(entry.path))
    return removed


def read_marker(out: str | os.PathLike[str]) -> dict | None:
    """The ``corpus.json`` of a complete corpus at ``out``; None when there is none (or it is not one of ours)."""
    try:
        meta = json.loads((Path(out) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) and meta.get("generator") == GENERATOR else None


def _arguments(meta: dict) -> dict:
    return {k: meta.get(k) for k in ("version", "seed", "n_clips", "n_style_clips", "mirror_fraction")}


def _describe_arguments(args: dict) -> str:
    return (f"version {args['version']}, seed {args['seed']}, {args['n_clips']} content clips, "
            f"{args['n_style_clips']} style clips, mirror fraction {args['mirror_fraction']}")


def _existing(out: Path, shown: str, wanted: dict) -> dict | None:
    """The marker of a complete corpus of ``wanted`` arguments at ``out``; None when ``out`` is missing or
    an empty folder; InputError for anything else (a file, other files, another corpus)."""
    if not os.path.lexists(out):
        return None
    if not out.is_dir():
        raise InputError(shown, "cannot write the corpus here", expected="a folder (or nothing) at this path",
                         found="a file")
    meta = read_marker(out)
    if meta is not None:
        if _arguments(meta) == wanted:
            return meta
        raise InputError(shown, "holds a complete corpus of other arguments", field=MARKER,
                         expected=_describe_arguments(wanted), found=_describe_arguments(_arguments(meta)) +
                         "; remove the folder to write it again, or choose another one")
    names = sorted(os.listdir(out))
    if not names:
        return None
    listing = ", ".join(names[:6]) + (f", ... ({len(names)} entries)" if len(names) > 6 else "")
    raise InputError(shown, f"not empty and no {MARKER} of a finished corpus: an incomplete corpus or other files",
                     expected=f"a missing or empty folder, or a complete corpus ({MARKER}, written last, marks one)",
                     found=f"{listing}; if this is a corpus half-written by an earlier version of hyperlora "
                           "(killed while writing in place), delete the folder and run again")


def _summary(shown: str, meta: dict, reused: bool, seconds: float = 0.0, records=None, plans=None) -> CorpusSummary:
    seed, n_clips, n_style = int(meta["seed"]), int(meta["n_clips"]), int(meta["n_style_clips"])
    if records is not None:
        actions = {a: sum(1 for r in records if r["action"] == a) for a in ACTION_NAMES}
        styles = {s: sum(1 for p in plans if p["style"] == s) for s in STYLE_NAMES}
    else:  # the plans are cheap seeded draws: no clip is generated
        drawn = [content_plan(seed, k, meta["mirror_fraction"])[0] for k in range(n_clips)]
        actions = {a: drawn.count(a) for a in ACTION_NAMES}
        chosen = [style_plan(seed, k)["style"] for k in range(n_style)]
        styles = {s: chosen.count(s) for s in STYLE_NAMES}
    return CorpusSummary(shown, seed, n_clips, int(meta["n_mirrored"]), n_style, dict(meta["splits"]), actions,
                         styles, int(meta.get("frames", 0)), seconds, reused)


def _place(tmp: Path, out: Path, shown: str, wanted: dict) -> dict | None:
    """Rename the finished ``tmp`` onto ``out`` (None), or, when another writer got there first with
    the same corpus, discard ``tmp`` and return that corpus's marker."""
    try:
        os.rename(tmp, out)  # onto nothing or an empty folder; atomic
        return None
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
            raise
    shutil.rmtree(tmp, ignore_errors=True)
    meta = _existing(out, shown, wanted)  # raises unless it is a complete corpus of our arguments
    if meta is None:  # emptied again meanwhile: a third party is busy here
        raise InputError(shown, "cannot write the corpus here", expected="a folder no other program changes",
                         found="its content changed while the corpus was written")
    return meta


def write_corpus(out_dir: str | os.PathLike[str], n_clips: int = DEFAULT_CLIPS,
                 n_style_clips: int = DEFAULT_STYLE_CLIPS, seed: int = 0, *,
                 mirror_fraction: float = MIRROR_FRACTION, workers: int | None = None) -> CorpusSummary:
    """Write the corpus at ``out_dir`` whole (see the module notes), or use the one already there.

    ``out_dir`` may be missing or an empty folder; one holding the complete corpus of these
    arguments is used as it is (``reused`` in the summary); anything else raises ``InputError``.
    """
    if n_clips < 1 or n_style_clips < 0:
        raise ValueError(f"n_clips >= 1 and n_style_clips >= 0 expected, found {n_clips} and {n_style_clips}")
    start = time.perf_counter()
    shown = str(out_dir)
    out = Path(os.path.realpath(out_dir))  # a symlinked out: write beside its target, on its filesystem
    wanted = {"version": CORPUS_VERSION, "seed": int(seed), "n_clips": n_clips, "n_style_clips": n_style_clips,
              "mirror_fraction": mirror_fraction}
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    meta = _existing(out, shown, wanted)
    if meta is not None:
        return _summary(shown, meta, True, time.perf_counter() - start)
    workers = default_workers(n_clips + n_style_clips) if workers is None else workers
    tmp = temporary_folder(out)
    tmp.mkdir()
    try:
        records = _write_humanml3d(tmp / "humanml3d", seed, n_clips, mirror_fraction, workers)
        plans = _write_100style(tmp / "100style", seed, n_style_clips, workers) if n_style_clips else []
        splits = {name: sum(len(r["ids"]) for r in records if r["split"] == name) for name, _ in SPLIT_SHARES}
        meta = {
            "version": CORPUS_VERSION, "generator": GENERATOR, "seed": int(seed), "fps": FPS,
            "n_clips": n_clips, "n_mirrored": sum(len(r["ids"]) - 1 for r in records), "n_style_clips": n_style_clips,
            "mirror_fraction": mirror_fraction, "splits": splits, "actions": list(ACTION_NAMES),
            "styles": list(STYLE_NAMES), "unseen_styles": list(UNSEEN_STYLES),
            "content_codes": {c: list(a) for c, a in CODE_ACTIONS.items()},
            "style_frames": list(STYLE_FRAMES),
            "frames": sum(r["frames"] for r in records) + sum(p["frames"] for p in plans),
        }
        write_text(tmp / MARKER, json.dumps(meta, indent=1) + "\n")  # last: the corpus is complete
        winner = _place(tmp, out, shown, wanted)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if winner is not None:
        return _summary(shown, winner, True, time.perf_counter() - start)
    return _summary(shown, meta, False, time.perf_counter() - start, records, plans)
