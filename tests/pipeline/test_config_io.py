"""Reading job configuration: YAML/TOML files, flags over files, every bad value named."""
from __future__ import annotations

import argparse
import dataclasses

import pytest
import yaml

from hyperlora_core.diffusion.config import SamplerConfig
from hyperlora_core.errors import InputError
from hyperlora_core.pipeline.config import AugmentConfig, TransferConfig
from hyperlora_core.pipeline.config_io import add_config_flags, config_from_args, flag_names, load_config


def write_yaml(path, data) -> str:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


# ---- files -------------------------------------------------------------------------------------

def test_load_config_without_file_or_overrides_gives_the_defaults():
    assert load_config(AugmentConfig) == AugmentConfig()
    assert load_config(TransferConfig, None, {}) == TransferConfig()


def test_yaml_round_trip(tmp_path):
    cfg = AugmentConfig(out="memory://runs/a", prompts=12, styles=3, variants=2, frames=100, seed=7,
                        write_features=False, gpus_per_actor=0.5, prompt_split="val",
                        sampler=SamplerConfig(w_text=5.0, style_guidance=False))
    path = write_yaml(tmp_path / "job.yaml", cfg.to_dict())
    assert load_config(AugmentConfig, path) == cfg


def test_toml_file_with_a_sampler_table(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text('source = "/data/HumanML3D"\nsource_split = "test"\nsources = 5\ntext = ""\n'
                    'skip_bad_inputs = true\nbatch_size = 4.0\n\n[sampler]\nsteps = 20\nw_style = 2.5\n',
                    encoding="utf-8")
    cfg = load_config(TransferConfig, str(path))
    assert (cfg.source, cfg.source_split, cfg.sources, cfg.text, cfg.skip_bad_inputs) == \
        ("/data/HumanML3D", "test", 5, "", True)
    assert cfg.batch_size == 4 and type(cfg.batch_size) is int
    assert cfg.sampler == SamplerConfig(steps=20, w_style=2.5)


def test_empty_yaml_file_means_defaults(tmp_path):
    path = tmp_path / "empty.yml"
    path.write_text("# nothing set\n")
    assert load_config(AugmentConfig, str(path)) == AugmentConfig()


def test_unknown_key_names_the_key_the_file_and_the_valid_keys(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"prompt_sorce": "x"})
    with pytest.raises(InputError) as err:
        load_config(AugmentConfig, path)
    message = str(err.value)
    assert path in message and "prompt_sorce" in message and "prompt_source" in message and "variants" in message


def test_unknown_sampler_key_names_it(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"sampler": {"w_txt": 5}})
    with pytest.raises(InputError) as err:
        load_config(AugmentConfig, path)
    assert path in str(err.value) and "w_txt" in str(err.value) and "w_text" in str(err.value)


def test_transfer_has_no_variants(tmp_path):
    with pytest.raises(InputError, match="variants"):
        load_config(TransferConfig, write_yaml(tmp_path / "t.yaml", {"variants": 2}))


@pytest.mark.parametrize("key, value, expected", [
    ("variants", "two", "an integer"),
    ("prompts", -3, ">= 1"),
    ("batch_size", 0, ">= 1"),
    ("seed", 1.5, "an integer"),
    ("write_features", 1, "true or false"),
    ("styles", True, "an integer"),
    ("prompt_source", None, "a string"),
    ("frames", 500, "[40, 196]"),
    ("cpus_per_actor", float("inf"), "finite"),
    ("out", "", "non-empty"),
])
def test_bad_values_name_key_expected_and_found(tmp_path, key, value, expected):
    path = tmp_path / "job.yaml"
    path.write_text(yaml.safe_dump({key: value}))
    with pytest.raises(InputError) as err:
        load_config(AugmentConfig, str(path))
    assert err.value.field == key and expected in err.value.expected and repr(value) in err.value.found
    assert str(path) in str(err.value)


def test_optional_fields_take_null_and_integral_floats_are_ints(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"prompts": None, "variants": 3.0, "gpus_per_actor": 1})
    cfg = load_config(AugmentConfig, path)
    assert cfg.prompts is None and cfg.variants == 3 and cfg.gpus_per_actor == 1.0


@pytest.mark.parametrize("text, problem", [
    ("out: [unclosed\n", "malformed YAML"),
    ("- a\n- b\n", "bad config file"),
])
def test_unparsable_files_name_the_file(tmp_path, text, problem):
    path = tmp_path / "job.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=problem) as err:
        load_config(AugmentConfig, str(path))
    assert err.value.source == str(path)


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(InputError, match="missing config file"):
        load_config(AugmentConfig, str(tmp_path / "nope.yaml"))
    (tmp_path / "job.json").write_text("{}")
    with pytest.raises(InputError, match=".yaml, .yml or .toml"):
        load_config(AugmentConfig, str(tmp_path / "job.json"))


def test_sampler_errors_become_input_errors_naming_the_key(tmp_path):
    with pytest.raises(InputError) as err:
        load_config(AugmentConfig, write_yaml(tmp_path / "a.yaml", {"sampler": {"steps": 0}}))
    assert err.value.field == "sampler.steps" and "a.yaml" in err.value.source
    with pytest.raises(InputError) as err:
        load_config(AugmentConfig, None, {"sampler": {"guidance_start": 0.9, "guidance_end": 0.5}})
    assert err.value.field.startswith("sampler.guidance_")
    with pytest.raises(InputError, match="inversion_condition"):
        load_config(AugmentConfig, None, {"sampler.inversion_condition": "sideways"})


def test_overrides_win_and_merge_into_the_file_sampler(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"prompts": 10, "variants": 2, "sampler": {"w_text": 4.0, "steps": 30}})
    cfg = load_config(AugmentConfig, path, {"prompts": 20, "sampler": {"w_style": 0.5}, "sampler.steps": 25})
    assert (cfg.prompts, cfg.variants) == (20, 2)
    assert cfg.sampler == SamplerConfig(w_text=4.0, w_style=0.5, steps=25)


# ---- flags -------------------------------------------------------------------------------------

def test_flags_override_the_file(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"prompts": 10, "variants": 2, "out": "a", "write_features": True})
    cfg = config_from_args(AugmentConfig, ["--config", path, "--prompts", "20", "--out", "b", "--no-write-features"])
    assert (cfg.prompts, cfg.variants, cfg.out, cfg.write_features) == (20, 2, "b", False)


def test_flags_not_given_leave_the_file_alone(tmp_path):
    path = write_yaml(tmp_path / "job.yaml", {"batch_size": 3, "include_unstylized": True})
    cfg = config_from_args(AugmentConfig, ["--config", path])
    assert cfg.batch_size == 3 and cfg.include_unstylized is True


def test_sampler_flags():
    cfg = config_from_args(AugmentConfig, ["--sampler.w_text", "5", "--sampler.style_guidance", "false",
                                           "--sampler.inversion-condition", "text", "--steps", "8"])
    assert cfg.sampler.w_text == 5.0 and cfg.sampler.style_guidance is False
    assert cfg.sampler.inversion_condition == "text" and cfg.sampler_config().steps == 8


def test_flag_values_none_and_text():
    cfg = config_from_args(TransferConfig, ["--sources", "none", "--text", "a person jumps", "--gpus-per-actor", "0"])
    assert cfg.sources is None and cfg.text == "a person jumps" and cfg.gpus_per_actor == 0.0


@pytest.mark.parametrize("argv, field", [
    (["--variants", "two"], "variants"),
    (["--batch-size", "0"], "batch_size"),
    (["--sampler.style_guidance", "maybe"], "sampler.style_guidance"),
    (["--sampler.steps", "0"], "sampler.steps"),
])
def test_bad_flag_values_name_the_flag(argv, field):
    with pytest.raises(InputError) as err:
        config_from_args(AugmentConfig, argv)
    assert err.value.field == field and argv[0] in err.value.source


def test_unknown_flags_and_missing_values_are_input_errors():
    with pytest.raises(InputError, match="--prompt-sorce"):
        config_from_args(AugmentConfig, ["--prompt-sorce", "x"])
    with pytest.raises(InputError, match="--prompts"):
        config_from_args(AugmentConfig, ["--prompts"])
    with pytest.raises(InputError, match="--variants"):
        config_from_args(TransferConfig, ["--variants", "2"])


def test_every_flag_exists_and_its_help_says_its_default():
    parser = add_config_flags(argparse.ArgumentParser(), AugmentConfig)
    options = {o: a for a in parser._actions for o in a.option_strings}
    for name in flag_names(AugmentConfig):
        assert name in options, name
    for f in dataclasses.fields(AugmentConfig):
        if f.name != "sampler":
            assert "default:" in options["--" + f.name.replace("_", "-")].help, f.name
    for f in dataclasses.fields(SamplerConfig):
        assert "default:" in options[f"--sampler.{f.name}"].help, f.name
    assert "(default: 16)" in options["--batch-size"].help
    assert "(default: true)" in options["--write-features"].help
    assert "--no-write-features" in options
    parser.format_help()  # no stray '%' in any help text
