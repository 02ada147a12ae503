"""The weight-file pair (<name>.safetensors + <name>.json): written into folders that do not exist yet, and every
refusal on load names the file, the problem, what was expected and what was found."""
from __future__ import annotations

import hashlib
import json

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.tensor_file import (file_sha256, load_tensor_file, read_json, save_tensor_file,
                                               tensor_file_paths)

TENSORS = {"w": torch.arange(6, dtype=torch.float32).reshape(2, 3)}


def test_a_pair_is_written_into_folders_that_do_not_exist_yet_and_read_back(tmp_path):
    folder = tmp_path / "a" / "b" / "c"
    digest = save_tensor_file(folder, "net", "unit", TENSORS, {"config": {"width": 3}})
    meta_path, weights = tensor_file_paths(folder, "net")
    assert digest == file_sha256(weights) == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert meta_path.read_text(encoding="utf-8").endswith("}\n")
    tensors, doc = load_tensor_file(folder, "net", "unit")
    assert torch.equal(tensors["w"], TENSORS["w"])
    assert doc == {"config": {"width": 3}, "kind": "unit", "sha256": digest, "format": 1}


def test_file_sha256_reads_files_larger_than_its_block(tmp_path):
    path = tmp_path / "big.bin"
    data = bytes(range(256)) * (3 * 4096 + 7)  # 3 MiB and a bit: several 1 MiB blocks and a short last one
    path.write_bytes(data)
    assert file_sha256(path) == hashlib.sha256(data).hexdigest()


def test_a_missing_pair_is_refused_with_the_default_wording(tmp_path):
    with pytest.raises(InputError) as err:
        load_tensor_file(tmp_path, "net", "unit")
    e = err.value
    assert (e.source, e.problem, e.expected, e.found) == (str(tmp_path / "net.json"), "model file not found",
                                                          "a file written by save_tensor_file", "no such file")


def test_a_wrong_kind_is_refused_by_the_json_files_name(tmp_path):
    save_tensor_file(tmp_path, "net", "vae", TENSORS, {})
    with pytest.raises(InputError) as err:
        load_tensor_file(tmp_path, "net", "denoiser")
    e = err.value
    assert (e.source, e.problem, e.field, e.expected, e.found) == (str(tmp_path / "net.json"), "wrong model kind",
                                                                   "kind", "'denoiser'", "'vae'")


def test_changed_weights_are_refused_with_both_hashes(tmp_path):
    recorded = save_tensor_file(tmp_path, "net", "unit", TENSORS, {})
    _, weights = tensor_file_paths(tmp_path, "net")
    save_tensor_file(tmp_path / "other", "net", "unit", {"w": TENSORS["w"] + 1}, {})
    weights.write_bytes(tensor_file_paths(tmp_path / "other", "net")[1].read_bytes())
    with pytest.raises(InputError) as err:
        load_tensor_file(tmp_path, "net", "unit")
    e = err.value
    assert (e.source, e.problem, e.field, e.expected, e.found) == (
        str(weights), "weights do not match the hash recorded beside them", "sha256", recorded, file_sha256(weights))


def test_read_json_names_the_file_and_says_what_it_expected(tmp_path):
    bad = tmp_path / "net.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(InputError) as err:
        read_json(bad, "unreadable model JSON")
    e = err.value
    assert (e.source, e.problem, e.expected) == (str(bad), "unreadable model JSON", "a JSON object")
    assert e.found.startswith("JSONDecodeError: ")
    with pytest.raises(InputError) as err:  # a missing file is an error here, never None
        read_json(tmp_path / "absent.json", "unreadable model JSON")
    assert (err.value.problem, err.value.expected, err.value.found) == ("unreadable model JSON", "a JSON object",
                                                                        "no file")
    good = tmp_path / "ok.json"
    good.write_text(json.dumps({"a": 1}), encoding="utf-8")
    assert read_json(good, "x") == {"a": 1}
