"""Reading reference checkpoints: each refusal by its full message (file, field, expected, found), and what is
accepted around each refusal's edge. The messages are what a user fixes a file from, so they are pinned."""
from __future__ import annotations

import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.checkpoint import _as_state_dict, _take_sinusoid_tables, read_torch_checkpoint, salad_state_dict
from hyperlora_core.models.layers import sinusoid


def test_a_missing_file_and_a_folder_are_refused_differently(tmp_path):
    with pytest.raises(InputError) as err:
        read_torch_checkpoint(tmp_path / "absent.tar")
    assert str(err.value) == (f"{tmp_path / 'absent.tar'}: checkpoint file not found; expected an existing file; "
                              "found no such file")
    with pytest.raises(InputError) as err:
        read_torch_checkpoint(tmp_path)
    assert str(err.value) == f"{tmp_path}: checkpoint file not found; expected an existing file; found not a regular file"


def test_an_unreadable_file_names_the_reader_s_first_line(tmp_path):
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"not a zip at all\nsecond line")
    with pytest.raises(InputError) as err:
        read_torch_checkpoint(bad)
    msg = str(err.value)
    assert msg.startswith(f"{bad}: unreadable checkpoint (truncated, corrupt or not a weights-only torch file); "
                          "expected a complete torch.save file loadable with weights_only=True; found ")
    found = msg.split("; found ", 1)[1]
    assert ": " in found and "\n" not in found and len(found) <= 300 + 40
    assert err.value.__suppress_context__


def test_a_weights_only_file_reads_back(tmp_path):
    path = tmp_path / "ok.tar"
    torch.save({"vae": {"w": torch.ones(2)}}, path)
    assert torch.equal(read_torch_checkpoint(path)["vae"]["w"], torch.ones(2))


def test_a_state_dict_must_be_a_mapping_of_names_to_tensors():
    with pytest.raises(InputError) as err:
        _as_state_dict([1, 2], "f.tar", "vae")
    assert str(err.value) == "f.tar: not a state dict; field vae; expected a mapping of name -> tensor; found list"
    with pytest.raises(InputError) as err:
        _as_state_dict({"a": torch.ones(1), "b": 3, "c": "x"}, "f.tar", None)
    assert str(err.value) == "f.tar: state dict holds a non-tensor entry; field b; expected a tensor; found int"
    with pytest.raises(InputError) as err:
        _as_state_dict({"a": torch.ones(1), 7: torch.ones(1)}, "f.tar", None)
    assert str(err.value) == "f.tar: state dict holds a non-tensor entry; field 7; expected a tensor; found Tensor"
    src = {"a": torch.ones(1)}
    out = _as_state_dict(src, "f.tar", None)
    assert out == src and out is not src and type(out) is dict


def test_an_unknown_part_is_refused_before_the_file_is_read(tmp_path):
    with pytest.raises(InputError) as err:
        salad_state_dict(tmp_path / "absent.tar", "adapter")
    assert str(err.value) == "part: unknown checkpoint part; expected one of ('vae', 'denoiser'); found 'adapter'"


def test_a_checkpoint_without_the_part_lists_its_keys(tmp_path):
    path = tmp_path / "net.tar"
    torch.save({f"k{i:02d}": i for i in range(12)} | {"opt": {"lr": 1}}, path)
    with pytest.raises(InputError) as err:
        salad_state_dict(path, "vae")
    keys = sorted([f"k{i:02d}" for i in range(12)] + ["opt"])[:10]
    assert str(err.value) == (f"{path}: no 'vae' entry in the checkpoint; field vae; expected a dict with key 'vae' "
                              f"(SALAD net_best_fid.tar) or a bare state dict; found keys {keys}")
    torch.save([torch.ones(1)], path)
    with pytest.raises(InputError, match=r"no 'denoiser' entry in the checkpoint; field denoiser; .*; found list$"):
        salad_state_dict(path, "denoiser")
    torch.save({}, path)  # an empty dict is not a bare state dict
    with pytest.raises(InputError, match=r"found keys \[\]$"):
        salad_state_dict(path, "vae")


def test_the_part_s_entry_wins_over_a_bare_state_dict_and_clip_keys_are_dropped(tmp_path):
    path = tmp_path / "net.tar"
    part = {"enc.w": torch.ones(1), "clip_model.x": torch.ones(1)}
    torch.save({"vae": part, "denoiser": {"d.w": torch.ones(1)}, "epoch": 3}, path)
    assert list(salad_state_dict(path, "vae")) == ["enc.w"]
    torch.save(part, path)  # bare
    assert list(salad_state_dict(path, "vae")) == ["enc.w"]
    torch.save({"vae": {"w": torch.ones(1), "n": 1}}, path)
    with pytest.raises(InputError, match="field n; expected a tensor; found int"):
        salad_state_dict(path, "vae")


def test_a_bare_state_dict_is_taken_only_when_every_value_is_a_tensor(tmp_path):
    path = tmp_path / "net.tar"
    torch.save({"w": torch.ones(1), "step": 5}, path)
    with pytest.raises(InputError, match="no 'vae' entry"):
        salad_state_dict(path, "vae")


def test_stored_sinusoid_tables_are_checked_dropped_and_only_for_the_denoiser(tmp_path):
    path = tmp_path / "net.tar"
    table = sinusoid(torch.arange(1000), 8).unsqueeze(1)  # [T, 1, W], as the reference stores it
    torch.save({"denoiser": {"w": torch.ones(1), "pos_emb.pe": table, "timestep_emb.pe": table.double()}}, path)
    assert list(salad_state_dict(path, "denoiser")) == ["w"]
    torch.save({"vae": {"w": torch.ones(1), "pos_emb.pe": table}}, path)
    assert sorted(salad_state_dict(path, "vae")) == ["pos_emb.pe", "w"]


@pytest.mark.parametrize("key", ["pos_emb.pe", "timestep_emb.pe"])
def test_a_different_sinusoid_table_is_refused_with_its_shape(key):
    table = sinusoid(torch.arange(1200), 8).unsqueeze(1)
    swapped = table.flip(-1)  # cos and sin exchanged
    with pytest.raises(InputError) as err:
        _take_sinusoid_tables({key: swapped}, "d.tar")
    assert str(err.value) == (f"d.tar: stored sinusoid table differs from the one this model computes; field {key}; "
                              "expected sin on even, cos on odd channels, frequencies 10000^(-2i/W); "
                              "found a table of shape (1200, 1, 8) with other values")
    # past row 1000 the table is not compared; within 1e-4 it is the same table
    longer = table.clone()
    longer[1000] += 1.0
    assert _take_sinusoid_tables({key: longer, "w": torch.ones(1)}, "d.tar") == {"w": torch.ones(1)}
    near = table + 5e-5
    assert _take_sinusoid_tables({key: near}, "d.tar") == {}
    far = table.clone()
    far[999, 0, 3] += 2e-4
    with pytest.raises(InputError):
        _take_sinusoid_tables({key: far}, "d.tar")


def test_a_short_table_is_compared_over_its_own_rows():
    table = sinusoid(torch.arange(10), 6)
    assert _take_sinusoid_tables({"pos_emb.pe": table}, "d.tar") == {}
    bad = table.clone()
    bad[9, 0] += 1.0
    with pytest.raises(InputError, match=r"found a table of shape \(10, 6\)"):
        _take_sinusoid_tables({"pos_emb.pe": bad}, "d.tar")


EXECUTED = []


def _record_execution(tag):  # what unpickling the payload below would call
    EXECUTED.append(tag)
    return tag


class _Payload:
    def __reduce__(self):
        return (_record_execution, ("unpickled",))


def test_a_checkpoint_that_needs_unpickling_code_is_refused_without_running_it(tmp_path):
    path = tmp_path / "evil.tar"
    torch.save({"vae": {"w": torch.ones(2)}, "extra": _Payload()}, path)
    with pytest.raises(InputError) as err:
        read_torch_checkpoint(path)
    assert EXECUTED == []  # weights_only: the payload's callable was never called
    assert str(err.value).startswith(f"{path}: unreadable checkpoint (truncated, corrupt or not a weights-only torch file)")
    assert "UnpicklingError" in str(err.value)
