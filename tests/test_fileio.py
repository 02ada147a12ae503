"""The one atomic writer and JSON reader every file of the package goes through."""
from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from hyperlora_core import fileio
from hyperlora_core.errors import InputError


@pytest.fixture(params=["local", "memory"])
def root(request, tmp_path):
    if request.param == "local":
        yield str(tmp_path)
        return
    url = f"memory://fileio-{id(request)}"
    yield url
    fs, path = fileio.filesystem(url)
    if fs.exists(path):
        fs.rm(path, recursive=True)


def _names(root, sub=""):
    fs, path = fileio.filesystem(f"{root}/{sub}" if sub else root)
    return sorted(p.rsplit("/", 1)[-1] for p in fs.ls(path, detail=False))


def test_bytes_and_writer_functions_land_under_the_final_name_with_parents_created(root):
    url = f"{root}/a/b/file.bin"
    assert fileio.atomic_write(url, b"\x00\x01") == url
    fileio.atomic_write(f"{root}/a/b/other.bin", lambda f: f.write(b"xyz"))
    fs, path = fileio.filesystem(url)
    assert fs.cat_file(path) == b"\x00\x01"
    assert _names(root, "a/b") == ["file.bin", "other.bin"]  # no temporary file left behind


def test_a_failed_write_names_the_url_keeps_the_old_file_and_leaves_no_temporary(root):
    url = f"{root}/x.json"
    fileio.write_json(url, {"v": 1})

    def fails(f):
        f.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(InputError) as err:
        fileio.atomic_write(url, fails, problem="cannot write cache entry")
    assert err.value.source == url and err.value.problem == "cannot write cache entry"
    assert "disk on fire" in str(err.value)
    assert fileio.read_json(url) == {"v": 1}
    assert _names(root) == ["x.json"]


def test_temporary_names_are_recognised_and_final_names_are_not():
    assert fileio.is_temporary(".shard-000001.parquet.tmp-0123abcd")
    assert not fileio.is_temporary("shard-000001.parquet")
    assert not fileio.is_temporary(".hidden")


def test_read_json_says_absent_missing_or_malformed_naming_the_file(root):
    assert fileio.read_json(f"{root}/none.json") is None
    with pytest.raises(InputError, match="none.json: missing file"):
        fileio.read_json(f"{root}/none.json", what="a plan", missing_ok=False)
    fileio.write_text(f"{root}/bad.json", "{not json")
    with pytest.raises(InputError) as err:
        fileio.read_json(f"{root}/bad.json", what="a plan")
    assert err.value.source == f"{root}/bad.json" and err.value.problem == "unreadable JSON"
    assert err.value.expected == "a plan"


def test_json_is_written_in_one_canonical_form():
    assert fileio.json_bytes({"b": 1, "a": [1, 2]}) == b'{\n "a": [\n  1,\n  2\n ],\n "b": 1\n}\n'


def test_npy_and_npz_bytes_round_trip_and_never_pickle():
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    np.testing.assert_array_equal(np.load(io.BytesIO(fileio.npy_bytes(a)), allow_pickle=False), a)
    z = np.load(io.BytesIO(fileio.npz_bytes(a=a, meta=np.array("{}"))), allow_pickle=False)
    np.testing.assert_array_equal(z["a"], a)
    assert str(z["meta"]) == "{}"
    with pytest.raises(ValueError, match="object array"):
        fileio.npz_bytes(bad=np.array([{"x": 1}], dtype=object))
    with pytest.raises(ValueError):
        fileio.npy_bytes(np.array([{"x": 1}], dtype=object))


def test_images_take_the_format_of_their_suffix(tmp_path):
    img = Image.new("RGB", (4, 3), (255, 0, 0))
    fileio.save_image(img, tmp_path / "a.png")
    fileio.save_image(img, tmp_path / "a.gif", save_all=True, append_images=[img])
    assert Image.open(tmp_path / "a.png").format == "PNG" and Image.open(tmp_path / "a.gif").format == "GIF"
    with pytest.raises(ValueError, match="unknown image suffix"):
        fileio.save_image(img, tmp_path / "a.nope")


def test_an_unknown_protocol_is_refused_naming_the_url():
    with pytest.raises(InputError, match="nosuchproto://x: unsupported URL"):
        fileio.filesystem("nosuchproto://x")
