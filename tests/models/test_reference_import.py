"""``bundle_from_reference`` in this process: the reference repository's paths, each refusal by its full message,
and the loaded statistics exactly as the files hold them.

The CLI tests (``tests/cli/test_import_reference.py``) run the same code in a subprocess, where a mutation run cannot
see which lines they reach; these call it directly on the same reference-layout fixtures."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.reference_import import ReferenceFiles, _stat, bundle_from_reference

META = "checkpoints/t2m/Comp_v6_KLD005/meta"
LAYOUT = {
    "vae": "checkpoints/t2m/t2m_vae_gelu/model/net_best_fid.tar",
    "denoiser": "checkpoints/t2m/t2m_denoiser_vpred_vaegelu/model/net_best_fid.tar",
    "adapter": "checkpoints/t2sm/ours/epoch_0100.ckpt",
    "mean": f"{META}/mean.npy",
    "std": f"{META}/std.npy",
}


@pytest.fixture()
def root(reference_root) -> Path:
    """The shared reference layout (tests/conftest.py) with a float64 mean on disk: the bundle holds float32."""
    np.save(reference_root / LAYOUT["mean"], np.random.default_rng(1).normal(size=263))
    return reference_root


def test_under_names_the_reference_repository_s_paths(tmp_path):
    files = ReferenceFiles.under(tmp_path)
    assert {k: getattr(files, k) for k in LAYOUT} == {k: tmp_path / v for k, v in LAYOUT.items()}


def test_under_takes_overrides_and_ignores_the_ones_left_unset(tmp_path):
    files = ReferenceFiles.under(tmp_path, adapter="elsewhere/a.ckpt", std=None)
    assert files.adapter == Path("elsewhere/a.ckpt")
    assert files.std == tmp_path / LAYOUT["std"]
    assert files.vae == tmp_path / LAYOUT["vae"]


def test_missing_lists_each_absent_file_with_its_role_in_field_order(root):
    files = ReferenceFiles.under(root)
    assert files.missing() == []
    (root / LAYOUT["denoiser"]).unlink()
    (root / LAYOUT["std"]).unlink()
    assert files.missing() == [("denoiser", root / LAYOUT["denoiser"]), ("std", root / LAYOUT["std"])]
    (root / LAYOUT["mean"]).unlink()
    (root / LAYOUT["mean"]).mkdir()  # a folder where the file should be is missing too
    assert [name for name, _ in files.missing()] == ["denoiser", "mean", "std"]


def test_a_missing_file_is_refused_with_its_role_and_how_many_more_are_missing(root, reference_config):
    (root / LAYOUT["adapter"]).unlink()
    with pytest.raises(InputError) as one:
        bundle_from_reference(ReferenceFiles.under(root), reference_config)
    assert str(one.value) == (f"{root / LAYOUT['adapter']}: missing reference file; field adapter; "
                              "expected an existing file; found nothing at that path")
    (root / LAYOUT["vae"]).unlink()
    (root / LAYOUT["mean"]).unlink()
    with pytest.raises(InputError) as three:
        bundle_from_reference(ReferenceFiles.under(root), reference_config)
    assert str(three.value) == (f"{root / LAYOUT['vae']}: missing reference file; field vae; "
                                "expected an existing file; found nothing at that path (and 2 more missing)")


def test_the_bundle_holds_the_files_statistics_as_float32_and_is_in_eval_mode(root, reference_config):
    bundle = bundle_from_reference(ReferenceFiles.under(root), reference_config)
    assert bundle.config == reference_config
    mean, std = np.load(root / LAYOUT["mean"]), np.load(root / LAYOUT["std"])
    assert bundle.mean.dtype == torch.float32 and bundle.std.dtype == torch.float32
    assert np.array_equal(bundle.mean.numpy(), mean.astype(np.float32))
    assert np.array_equal(bundle.std.numpy(), std)
    assert not any(m.training for m in (bundle.vae, bundle.denoiser, bundle.style_encoder, bundle.hyperlora))


def test_the_paper_s_sizes_are_the_default_and_refuse_the_small_fixtures(root):
    with pytest.raises(InputError, match="net_best_fid.tar"):
        bundle_from_reference(ReferenceFiles.under(root))


@pytest.mark.parametrize("name", ["mean", "std"])
def test_statistics_of_the_wrong_shape_are_refused_with_dtype_and_shape(tmp_path, name):
    path = tmp_path / f"{name}.npy"
    np.save(path, np.ones(262, dtype=np.float32))
    with pytest.raises(InputError) as err:
        _stat(path, name)
    assert str(err.value) == (f"{path}: wrong feature statistics; field {name}; expected a numeric (263,) array; "
                              "found float32 (262,)")
    np.save(path, np.ones((263, 1)))
    with pytest.raises(InputError, match=r"found float64 \(263, 1\)"):
        _stat(path, name)


def test_non_numeric_statistics_are_refused(tmp_path):
    path = tmp_path / "mean.npy"
    np.save(path, np.array(["a"] * 263))
    with pytest.raises(InputError, match=r"expected a numeric \(263,\) array; found <U1 \(263,\)"):
        _stat(path, "mean")


def test_an_object_array_is_refused_without_unpickling_it(tmp_path):
    path = tmp_path / "std.npy"
    np.save(path, np.array([object()] * 263, dtype=object), allow_pickle=True)
    with pytest.raises(InputError) as err:
        _stat(path, "std")
    msg = str(err.value)
    assert msg.startswith(f"{path}: unreadable feature statistics; field std; "
                          "expected a numeric (263,) .npy array; found ")
    assert "allow_pickle" in msg


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_statistics_are_refused(tmp_path, bad):
    values = np.ones(263)
    values[100] = bad
    for name, tail in (("mean", ""), ("std", ", all > 0")):
        path = tmp_path / f"{name}.npy"
        np.save(path, values)
        with pytest.raises(InputError) as err:
            _stat(path, name)
        assert str(err.value) == (f"{path}: wrong feature statistics; field {name}; expected finite values{tail}; "
                                  "found non-finite or non-positive entries")


def test_a_std_must_be_positive_while_a_mean_may_be_zero_or_negative(tmp_path):
    values = np.linspace(-1.0, 1.0, 263)
    values[131] = 0.0
    path = tmp_path / "v.npy"
    np.save(path, values)
    out = _stat(path, "mean")
    assert out.dtype == np.float32 and np.array_equal(out, values.astype(np.float32))
    with pytest.raises(InputError, match="all > 0"):
        _stat(path, "std")
    positive = np.full(263, 1e-6)
    np.save(path, positive)
    assert np.array_equal(_stat(path, "std"), positive.astype(np.float32))
    positive[0] = 0.0
    np.save(path, positive)
    with pytest.raises(InputError, match="all > 0"):  # zero alone is enough
        _stat(path, "std")


def test_two_missing_files_count_one_more(root, reference_config):
    (root / LAYOUT["vae"]).unlink()
    (root / LAYOUT["std"]).unlink()
    with pytest.raises(InputError) as two:
        bundle_from_reference(ReferenceFiles.under(root), reference_config)
    assert str(two.value).endswith("found nothing at that path (and 1 more missing)")


@pytest.mark.parametrize("name", ["mean", "std"])
def test_bad_statistics_in_the_bundle_name_their_file_and_role(root, reference_config, name):
    np.save(root / LAYOUT[name], np.zeros(5))
    with pytest.raises(InputError) as err:
        bundle_from_reference(ReferenceFiles.under(root), reference_config)
    assert str(err.value) == (f"{root / LAYOUT[name]}: wrong feature statistics; field {name}; "
                              "expected a numeric (263,) array; found float64 (5,)")

