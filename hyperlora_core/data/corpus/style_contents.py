"""Style clips on content 100STYLE never records: the seen styles performing gestures, squats, jumps.

100STYLE (and the corpus's 100STYLE-layout set) records every style on locomotion and idling only,
so an adapter trained on it learns that a style means a walk: docs/fidelity.md measures stylized
clips at 0.72x the backbone's R-Precision, most of the loss on prompts that are not walks. This
folder gives the adapter stage the same styles on the other actions, captioned clip by clip.

Layout (the 100STYLE layout of :mod:`.writer`, plus captions)::

    new_joint_vecs/<id>.npy          (T, 263) float64, T from the action's own range
    texts/<id>.txt                   3 HumanML3D caption lines (``caption#tokens#0.0#0.0``)
    100STYLE_name_dict_Filter.txt    ``<id> <Style>_<CODE>_<NN>.bvh <label>``, CODE the action upper-cased
    100style_smoodi.json             style -> ids
    10content_smoodi.json            content code -> ids
    style_contents.json              the arguments; written last, it marks a complete folder

Only the seen styles are written (the unseen ones stay out of every stage). Clip ``n`` of style ``s``
has id ``(label(s) + 1) * 10000 + 5000 + n`` and cycles through ``actions``; each clip is a pure
function of (seed, style, n), on a stream of its own, so the corpus's own clips never move.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from ...errors import InputError
from ...fileio import write_text
from ...motion.features import joints_to_features
from .actions import ACTIONS
from .captions import caption_line
from .generate import clip_seed, generate_clip
from .pool import run_jobs
from .styles import STYLE_LABELS, STYLE_NAMES, UNSEEN_STYLES
from .writer import _save, _write_text, remove_stale_temporaries, temporary_folder

STYLE_CONTENT_STREAM = 4  # clip_seed stream; 0-3 belong to the corpus writer
GESTURE_ACTIONS = ("wave", "clap", "raise_arms", "punch", "kick", "squat", "bow", "jump", "jumping_jacks",
                   "jog_in_place")
MARKER = "style_contents.json"
ID_OFFSET = 5000  # beside the corpus's style ids (label + 1) * 10000 + n, n < 5000


def content_code(action: str) -> str:
    """The 100STYLE-style content code of an action (``raise_arms`` -> ``RAISEARMS``)."""
    return action.replace("_", "").upper()


def seen_styles() -> tuple[str, ...]:
    return tuple(s for s in STYLE_NAMES if s not in UNSEEN_STYLES)


def clip_plan(style: str, n: int, actions: tuple[str, ...] = GESTURE_ACTIONS) -> dict:
    """Action, take, code, label and id of clip ``n`` of ``style``."""
    action = actions[n % len(actions)]
    label = STYLE_LABELS[style]
    return {"style": style, "n": n, "action": action, "take": n // len(actions), "code": content_code(action),
            "label": label, "id": f"{(label + 1) * 10000 + ID_OFFSET + n:06d}"}


def _job(args: tuple) -> dict:
    root, seed, style, n, actions = args
    plan = clip_plan(style, n, actions)
    index = plan["label"] * ID_OFFSET + n  # unique per (style, n): the clip's own seed
    clip = generate_clip(plan["action"], style, clip_seed(seed, STYLE_CONTENT_STREAM, index))
    feats = joints_to_features(clip.raw).astype(np.float64)
    _save(Path(root) / "new_joint_vecs" / f"{plan['id']}.npy", feats)
    _write_text(Path(root) / "texts" / f"{plan['id']}.txt", [caption_line(c) for c in clip.captions])
    return {**plan, "frames": len(feats)}


def _arguments(per_style: int, seed: int, actions: tuple[str, ...]) -> dict:
    return {"per_style": int(per_style), "seed": int(seed), "actions": list(actions),
            "styles": list(seen_styles())}


def write_style_contents(out_dir: str | os.PathLike[str], per_style: int = 16, seed: int = 0,
                         actions: tuple[str, ...] = GESTURE_ACTIONS, workers: int = 1) -> dict:
    """Write the folder whole (a sibling temporary renamed onto ``out_dir``), or use the complete one there.

    Returns the arguments marker. A folder holding other arguments, or other files, is refused.
    """
    if not 2 <= per_style <= ID_OFFSET:
        raise ValueError(f"per_style: expected 2 to {ID_OFFSET} (a target needs a reference of its style; ids have "
                         f"room for {ID_OFFSET} clips a style), found {per_style}")
    unknown = [a for a in actions if a not in ACTIONS]
    if unknown or not actions:
        raise ValueError(f"actions: expected names from {', '.join(ACTIONS)}, found {list(actions)}")
    wanted = _arguments(per_style, seed, tuple(actions))

    def fill(tmp: Path) -> None:
        for sub in ("new_joint_vecs", "texts"):
            (tmp / sub).mkdir(parents=True)
        jobs = [(str(tmp), seed, s, n, tuple(actions)) for s in seen_styles() for n in range(per_style)]
        write_index(tmp, sorted(run_jobs(jobs, _job, workers), key=lambda p: p["id"]), seen_styles())

    return write_marked_folder(out_dir, MARKER, wanted, fill)


def write_index(root: Path, plans: list[dict], styles: tuple[str, ...]) -> None:
    """The 100STYLE-layout index files of ``plans`` (each with id, style, code, take and label)."""
    _write_text(root / "100STYLE_name_dict_Filter.txt",
                [f"{p['id']} {p['style']}_{p['code']}_{p['take']:02d}.bvh {p['label']}" for p in plans])
    by_style = {s: [p["id"] for p in plans if p["style"] == s] for s in styles}
    codes = sorted({p["code"] for p in plans})
    by_code = {c: [p["id"] for p in plans if p["code"] == c] for c in codes}
    write_text(root / "100style_smoodi.json", json.dumps(by_style, indent=1) + "\n")
    write_text(root / "10content_smoodi.json", json.dumps(by_code, indent=1) + "\n")


def write_marked_folder(out_dir: str | os.PathLike[str], marker: str, wanted: dict,
                        fill: Callable[[Path], None], what: str = "style contents") -> dict:
    """Write a folder whole: ``fill`` a sibling temporary, write ``marker`` (``wanted``) last, rename it onto
    ``out_dir``. A complete folder of the same arguments is used as it is; one of other arguments, or a non-empty
    folder without the marker, is refused, never mixed. Of two racing writers the second uses the first's."""
    shown = str(out_dir)
    out = Path(os.path.realpath(out_dir))
    if (out / marker).is_file():
        have = json.loads((out / marker).read_text(encoding="utf-8"))
        if have != wanted:
            raise InputError(shown, f"holds {what} of other arguments", field=marker,
                             expected=json.dumps(wanted), found=json.dumps(have))
        return have
    if out.exists() and any(out.iterdir()):
        raise InputError(shown, f"not empty and no {marker}", expected="a missing or empty folder",
                         found=", ".join(sorted(os.listdir(out))[:6]))
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    tmp = temporary_folder(out)
    try:
        fill(tmp)
        write_text(tmp / marker, json.dumps(wanted, indent=1) + "\n")  # last: the folder is complete
        try:
            os.rename(tmp, out)  # onto nothing or an empty folder; atomic
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            shutil.rmtree(tmp, ignore_errors=True)  # another writer finished first
            return write_marked_folder(out_dir, marker, wanted, fill, what)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return wanted
