"""Reading a job's settings: YAML/TOML config files and command-line flags, over the dataclass defaults.

A job reads its settings from, in increasing priority: the dataclass defaults
(:mod:`~hyperlora_core.pipeline.config`, the one place they are written down), a YAML or TOML file
(``--config``), and explicit overrides (the command-line flags a user actually typed).
:func:`load_config` does the file and overrides; :func:`add_config_flags` puts one flag per field on
a parser (every flag defaults to "not given", so no default is repeated here) and
:func:`config_from_namespace` / :func:`config_from_args` turn what was typed into a config. A bad
file, flag or value raises :class:`~hyperlora_core.errors.InputError` naming the file (or flag).

Example file (YAML; TOML takes the same keys, with ``[sampler]`` as a table)::

    out: s3://bucket/augment
    prompt_source: /data/HumanML3D
    prompt_split: test
    style_source: /data/100STYLE
    variants: 2
    sampler:
      w_text: 5.0
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
from pathlib import Path
from typing import Any, Callable, Mapping

import yaml

from ..diffusion.config import SamplerConfig
from ..errors import InputError
from .config import SAMPLER, C, JobConfig, Layer, build_config, field_hints, split_optional, type_words

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: TOML configs need 3.11's tomllib; YAML works everywhere
    tomllib = None  # type: ignore[assignment]

__all__ = ["load_config", "add_config_flags", "config_from_args", "config_from_namespace", "flag_names"]

_YAML_SUFFIXES = (".yaml", ".yml")
_TOML_SUFFIXES = (".toml",)
_NONE_WORDS = ("none", "null")
_TRUE_WORDS = ("true", "yes", "on", "1")
_FALSE_WORDS = ("false", "no", "off", "0")


# ---------------------------------------------------------------------------------------------- files

def _read_file(path: str) -> Mapping[str, Any]:
    """The top-level mapping of a YAML or TOML config file; ``InputError`` naming the file otherwise."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in _YAML_SUFFIXES + _TOML_SUFFIXES:
        raise InputError(path, "unsupported config file", expected="a .yaml, .yml or .toml file",
                         found=f"a {suffix or 'suffix-less'} file")
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "missing config file") from None
    except OSError as exc:
        raise InputError(path, "unreadable config file", found=exc.strerror or str(exc)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, "config file is not UTF-8", expected="UTF-8 text",
                         found=f"byte 0x{raw[exc.start]:02x} at offset {exc.start}") from None
    if suffix in _TOML_SUFFIXES:
        if tomllib is None:
            raise InputError(path, "TOML configs need Python 3.11 or newer", expected="a .yaml file here")
        try:
            data: Any = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(path, "malformed TOML", found=str(exc)) from None
    else:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise InputError(path, "malformed YAML", found=" ".join(str(exc).split())) from None
    if data is None:  # an empty (or all-comment) YAML file: every default
        return {}
    if not isinstance(data, Mapping):
        raise InputError(path, "bad config file", expected="a mapping of settings at the top level",
                         found=type(data).__name__)
    return data


def load_config(cls: type[C], path: str | None = None, overrides: Mapping[str, Any] | None = None, *,
                override_source: Callable[[str], str] | None = None) -> C:
    """``cls`` from its defaults, the YAML/TOML file at ``path`` (optional) and ``overrides`` (win).

    ``overrides`` uses the file's keys; sampler settings go either under ``"sampler"`` (a mapping,
    merged key by key into the file's) or as ``"sampler.<key>"``. ``override_source`` names where
    an override came from in errors (default: ``"overrides"``).
    """
    if not (isinstance(cls, type) and issubclass(cls, JobConfig)):
        raise TypeError(f"load_config: expected a JobConfig class, found {cls!r}")
    layers: list[Layer] = []
    if path is not None:
        source = str(path)
        layers.append((_read_file(source), lambda key: source))
    if overrides:
        layers.append((overrides, override_source or (lambda key: "overrides")))
    return build_config(cls, layers)


# ---------------------------------------------------------------------------------------------- flags

def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _help(text: str, default: Any) -> str:
    # None is shown as the word a flag takes for it.
    shown = "none" if default is None else default if isinstance(default, str) else json.dumps(default)
    # argparse %-formats help strings; a literal '%' would break --help.
    return f"{text} (default: {shown})".replace("%", "%%")


def add_config_flags(parser: argparse.ArgumentParser, cls: type[JobConfig]) -> argparse.ArgumentParser:
    """Add ``--config FILE``, one flag per field of ``cls`` and ``--sampler.KEY VALUE`` per sampler setting.

    Flags are ``--prompt-source`` for ``prompt_source``; booleans get ``--x/--no-x``; optional
    fields take ``none`` to mean null. Every flag defaults to ``argparse.SUPPRESS``, so a parsed
    namespace holds only what was typed (the file's values are not overwritten by defaults).
    Values stay text here; :func:`config_from_namespace` converts and checks them.
    """
    parser.add_argument("--config", metavar="FILE", default=argparse.SUPPRESS,
                        help="a YAML (.yaml/.yml) or TOML (.toml) file of settings; flags override it")
    hints = field_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name == SAMPLER:
            continue
        default = f.default
        base = split_optional(hints[f.name])[0]
        help_text = _help(f.metadata.get("help", f.name), default)
        if base is bool:
            parser.add_argument(_flag(f.name), dest=f.name, action=argparse.BooleanOptionalAction,
                                default=argparse.SUPPRESS, help=help_text)
        else:
            metavar = {int: "N", float: "X", str: "TEXT"}[base]
            parser.add_argument(_flag(f.name), dest=f.name, metavar=metavar, default=argparse.SUPPRESS,
                                help=help_text)
    group = parser.add_argument_group("sampler settings (hyperlora_core.diffusion.config.SamplerConfig)")
    for f in dataclasses.fields(SamplerConfig):
        names = [f"--{SAMPLER}.{f.name}"]
        if "_" in f.name:
            names.append(f"--{SAMPLER}.{f.name.replace('_', '-')}")
        group.add_argument(*names, dest=f"{SAMPLER}.{f.name}", metavar="VALUE", default=argparse.SUPPRESS,
                           help=_help(f"sampler {f.name}", f.default))
    return parser


def flag_names(cls: type[JobConfig]) -> list[str]:
    """Every flag :func:`add_config_flags` adds for ``cls`` (the main spelling of each), in field order."""
    names = ["--config"]
    for f in dataclasses.fields(cls):
        if f.name != SAMPLER:
            names.append(_flag(f.name))
            if split_optional(field_hints(cls)[f.name])[0] is bool:
                names.append("--no-" + f.name.replace("_", "-"))
    return names + [f"--{SAMPLER}.{f.name}" for f in dataclasses.fields(SamplerConfig)]


def _flag_name(key: str) -> str:
    if key.startswith(SAMPLER + "."):
        return "--" + key
    return _flag(key)


def parse_flag_value(text: Any, hint: Any, key: str) -> Any:
    """A flag's text as the field's type (``none`` -> None for optional fields); bad text -> ``InputError``."""
    if not isinstance(text, str):  # BooleanOptionalAction already gives a bool
        return text
    base, optional = split_optional(hint)
    word = text.strip().lower()
    if optional and word in _NONE_WORDS:
        return None
    source = f"command line ({_flag_name(key)})"
    try:
        if base is bool:
            if word in _TRUE_WORDS:
                return True
            if word in _FALSE_WORDS:
                return False
            raise ValueError(text)
        if base is int:
            try:
                return int(text)
            except ValueError:
                return float(text)  # '2.0' is accepted like in a file; _check_value wants it integral
        if base is float:
            return float(text)
    except ValueError:
        raise InputError(source, "bad flag value", field=key, expected=type_words(base, optional),
                         found=repr(text)) from None
    return text


def config_from_namespace(cls: type[C], namespace: argparse.Namespace) -> C:
    """The config that a namespace parsed with :func:`add_config_flags` describes (file, then flags)."""
    given = dict(vars(namespace))
    path = given.pop("config", None)
    hints = {**field_hints(cls), **{f"{SAMPLER}.{k}": v for k, v in field_hints(SamplerConfig).items()}}
    known = {f.name for f in dataclasses.fields(cls)}
    known |= {f"{SAMPLER}.{f.name}" for f in dataclasses.fields(SamplerConfig)}
    overrides = {key: parse_flag_value(value, hints[key], key) for key, value in given.items() if key in known}
    return load_config(cls, path, overrides, override_source=lambda key: f"command line ({_flag_name(key)})")


def config_from_args(cls: type[C], argv: list[str]) -> C:
    """Parse ``argv`` (``--config FILE`` plus field flags) into ``cls``; only typed flags override the file.

    ``--help`` prints every flag with its default and exits, as argparse does; any other problem
    (an unknown flag, a missing or bad value) raises ``InputError`` naming the flag.
    """
    parser = argparse.ArgumentParser(description=(cls.__doc__ or "").strip(), allow_abbrev=False,
                                     exit_on_error=False)
    add_config_flags(parser, cls)
    try:
        namespace, extra = parser.parse_known_args(list(argv))
    except argparse.ArgumentError as exc:
        raise InputError("command line", f"bad flag: {exc.message}", field=exc.argument_name) from None
    if extra:
        flags = flag_names(cls)
        close = difflib.get_close_matches(extra[0], flags, n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise InputError("command line", f"unknown argument{hint}", expected="one of " + ", ".join(flags),
                         found=" ".join(extra))
    return config_from_namespace(cls, namespace)
