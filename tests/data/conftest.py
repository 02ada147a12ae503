"""Fixtures for the data readers: the real reference files, copies of them, and small synthetic trees.

The real files stay in ``../shared/fixtures`` beside the project; tests that need to change a layout
copy them into ``tmp_path`` first (the originals are read-only and must never enter the repository).
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

_REPO = Path(__file__).resolve().parents[2]
# Beside the project; mutmut runs the tests from a copy at <repo>/mutants, one folder further down.
FIXTURES = next((p / "shared" / "fixtures" for p in _REPO.parents[:2] if (p / "shared" / "fixtures").is_dir()),
                _REPO.parent / "shared" / "fixtures")


def _need(sub: str) -> Path:
    path = FIXTURES / sub
    if not path.is_dir():
        pytest.skip(f"real-data fixtures not found at {path} (they live beside the project, "
                    "not in a user's clone); test skipped")
    return path


@pytest.fixture(scope="session")
def hml_fixture() -> Path:
    """The real HumanML3D files (one clip, Mean/Std, a caption file, the test split)."""
    return _need("humanml3d")


@pytest.fixture(scope="session")
def style_fixture() -> Path:
    """The real 100STYLE files (two clips, the filtered name dictionary, style/content JSONs)."""
    return _need("100style")


def copy_tree(src: Path, dst: Path) -> Path:
    """Copy a fixture folder into a writable place (plain file copies: the sources are read-only)."""
    for folder, _, files in os.walk(src):
        target = dst / Path(folder).relative_to(src)
        target.mkdir(parents=True, exist_ok=True)
        for name in files:
            shutil.copyfile(Path(folder) / name, target / name)
    return dst


def features(frames: int, seed: int = 0, dtype=np.float32) -> np.ndarray:
    """Random but finite (T, 263) features; the readers only check shape, values and length."""
    return np.random.default_rng(seed).normal(size=(frames, 263)).astype(dtype)


def caption(text: str = "a person walks forward", start: float | str = 0.0, end: float | str = 0.0) -> str:
    tokens = " ".join(f"{w}/NOUN" for w in text.split())
    return f"{text}#{tokens}#{start}#{end}"


def make_humanml3d(root: Path, clips: dict[str, int], *, stats: bool = True,
                   splits: dict[str, list[str]] | None = None) -> Path:
    """A small HumanML3D tree: each id gets ``frames`` feature frames and a one-line caption file."""
    (root / "new_joint_vecs").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(exist_ok=True)
    for i, (clip_id, frames) in enumerate(clips.items()):
        np.save(root / "new_joint_vecs" / f"{clip_id}.npy", features(frames, seed=i))
        (root / "texts" / f"{clip_id}.txt").write_text(caption() + "\n", encoding="utf-8")
    if stats:
        np.save(root / "Mean.npy", np.zeros(263, np.float32))
        np.save(root / "Std.npy", np.full(263, 2.0, np.float32))
    for name, ids in (splits or {}).items():
        (root / f"{name}.txt").write_text("\n".join(ids) + "\n")
    return root


@pytest.fixture(scope="session")
def build():
    """The builders above, as a fixture, so test modules need not import conftest by name."""
    return SimpleNamespace(copy_tree=copy_tree, features=features, caption=caption, humanml3d=make_humanml3d)
