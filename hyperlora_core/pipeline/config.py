"""Job configuration of the batch pipeline: typed, frozen dataclasses that are the one source of defaults.

A job's settings are :class:`AugmentConfig` or :class:`TransferConfig` (both :class:`JobConfig`). Their
field defaults are the only defaults there are: a config file and the command-line flags
(:mod:`~hyperlora_core.pipeline.config_io`) only ever override them. Every value is checked on the way
in, whether a config is constructed directly, built from a mapping (:meth:`JobConfig.from_dict`) or
read from a file or flags; a bad one raises :class:`~hyperlora_core.errors.InputError` naming where it
came from, the key, what was expected and what was found, so a typo never reaches a cluster.

:meth:`JobConfig.identity` holds the settings that decide the output bytes; a rerun into an output
that already holds a run compares identities (:func:`identity_diff`) before touching anything.

:func:`build_config` merges layers of settings (later wins) into a checked config; it, with
:func:`field_hints`, :func:`split_optional` and :func:`type_words`, is what ``config_io`` builds on.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import numbers
import re
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, TypeVar, Union

from ..diffusion.config import SamplerConfig
from ..errors import InputError
from ..typed_config import TypedConfig
from ..motion.skeleton import MAX_FRAMES, MIN_FRAMES

__all__ = ["JobConfig", "AugmentConfig", "TransferConfig", "identity_diff", "RUNTIME_KEYS", "EMBEDDED"]

EMBEDDED = "embedded"
SAMPLER = "sampler"
# Settings that change how a job runs, never what it writes: they stay out of the identity, so a
# rerun on a bigger cluster (or into a moved output) resumes the same run.
RUNTIME_KEYS = ("out", "cache", "ray_address", "actors", "cpus_per_actor", "gpus_per_actor", "threads",
                "retry_errors")

C = TypeVar("C", bound="JobConfig")


def _opt(default: Any, help: str, **checks: Any) -> Any:
    """A dataclass field carrying its help text and value checks (``min``, ``max``, ``empty_ok``)."""
    return field(default=default, metadata={"help": help, **checks})


@dataclass(frozen=True)
class JobConfig(TypedConfig):
    """Settings common to every batch job (augment and transfer)."""

    out: str = _opt("out/augment", "where the shards go: a local path or an fsspec URL")
    weights: str = _opt(EMBEDDED, "a model bundle directory, or 'embedded' for the shipped weights")
    scorers: str = _opt(EMBEDDED, "per-clip judges of the scorer columns: 'embedded' (the shipped style "
                                   "classifier and text-motion evaluator), a directory with style_classifier.* "
                                   "and evaluator.* (e.g. <eval out>/models), or 'none' (columns left null)")
    corpus: str = _opt("out/corpus", "where the embedded corpus lives (written there when a source "
                                     "says 'embedded' and it is missing)")
    style_source: str = _opt(EMBEDDED, "style references: 'embedded', a 100STYLE directory (SMooDi layout), "
                                       "a clip folder/URL, or 'none' (text only: the unstylized backbone)")
    style_labels: str | None = _opt(None, "keep only these styles: comma-separated style names, or 'seen' / "
                                          "'unseen' (the 100STYLE source's unseen_styles.txt); none: all")
    style_split: str | None = _opt(None, "split of the style source (none: every clip)")
    styles: int | None = _opt(None, "take only the first M style references (none: all)", min=1)
    batch_size: int = _opt(16, "clips per sampler batch", min=1)
    shard_size: int = _opt(64, "clips per output shard", min=1)
    seed: int = _opt(0, "base seed of every clip's noise", min=0)
    write_features: bool = _opt(True, "also write the 263-d features column")
    actors: int = _opt(0, "sampler actors (0: as many as the cluster fits)", min=0)
    cpus_per_actor: float | None = _opt(None, "CPUs reserved per sampler actor (none: one actor per CPU, "
                                        "together reserving all but one CPU for Ray Data's tasks)", min=0.0)
    gpus_per_actor: float | None = _opt(None, "GPUs per sampler actor (none: 1 when the cluster has GPUs, "
                                              "else 0)", min=0.0)
    threads: int = _opt(1, "torch threads per actor", min=1)
    ray_address: str | None = _opt(None, "Ray cluster address (none: the cluster this job runs on, or a "
                                         "new local one)")
    cache: str | None = _opt(None, "precompute cache location (none: <out>/cache)")
    skip_bad_inputs: bool = _opt(False, "record and skip bad style references and sources instead of "
                                        "refusing to start")
    retry_errors: bool = _opt(False, "also rerun the finished shards that recorded failed clips; their "
                                     "clip and error files are replaced")
    min_style_frames: int = _opt(MIN_FRAMES, "shortest usable style reference or source clip, in frames",
                                 min=1, max=MAX_FRAMES)
    steps: int | None = _opt(None, "sampler steps; shorthand that overrides sampler.steps", min=1)
    sampler: SamplerConfig = field(default_factory=SamplerConfig,
                                   metadata={"help": "sampler settings (hyperlora_core.diffusion.config)"})

    def __post_init__(self) -> None:
        # Direct construction gets the same checks as a config file; values are normalised in
        # place (an integral float for an int field becomes an int) so equal settings compare equal.
        hints = field_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            checked = _check_sampler(value, type(self).__name__) if f.name == SAMPLER else \
                _check_value(value, hints[f.name], f, f.name, type(self).__name__)
            if checked is not value:
                object.__setattr__(self, f.name, checked)

    # ---- views -----------------------------------------------------------------------------
    def sampler_config(self) -> SamplerConfig:
        """The sampler settings that run: ``sampler`` with ``steps`` applied when it is set."""
        return self.sampler if self.steps is None else self.sampler.replace(steps=self.steps)

    def cache_dir(self) -> str:
        """Where the precompute cache lives: ``cache``, or ``<out>/cache`` by default."""
        return self.cache if self.cache is not None else self.out.rstrip("/") + "/cache"

    def identity(self) -> dict[str, Any]:
        """The settings that determine the output bytes (everything but :data:`RUNTIME_KEYS`).

        ``steps`` is folded into ``sampler.steps`` (the steps that run), so ``steps: 20`` and
        ``sampler: {steps: 20}`` are the same run.
        """
        data = {k: v for k, v in self.to_dict().items() if k not in RUNTIME_KEYS and k != "steps"}
        data[SAMPLER] = self.sampler_config().to_dict()
        return {"config": type(self).__name__, **data}

    @classmethod
    def from_dict(cls: type[C], data: Mapping[str, Any], source: str = "<config>") -> C:
        """A config from a mapping shaped like a config file (e.g. a manifest's ``config``); unlike
        :meth:`TypedConfig.from_dict` it also coerces values the way a YAML file or a flag gives them."""
        return build_config(cls, [(data, lambda key: source)])


@dataclass(frozen=True)
class AugmentConfig(JobConfig):
    """An augment job: every prompt × every style reference × ``variants`` seeds."""

    prompt_source: str = _opt(EMBEDDED, "prompts: 'embedded', a HumanML3D directory, or a text file "
                                        "(one prompt per line, optional '<TAB>frames')")
    prompt_split: str | None = _opt(None, "HumanML3D split of the prompt source (none: every clip; for "
                                          "'embedded' the corpus's test split)")
    prompts: int | None = _opt(None, "take only the first N prompts (none: all)", min=1)
    variants: int = _opt(1, "clips per prompt × style, each from its own seed", min=1)
    frames: int | None = _opt(None, "clip length in frames (none: the prompt's source length, else "
                                    "default_frames)", min=MIN_FRAMES, max=MAX_FRAMES)
    default_frames: int = _opt(120, "clip length when neither frames nor the prompt gives one",
                               min=MIN_FRAMES, max=MAX_FRAMES)
    include_unstylized: bool = _opt(False, "also write one unstylized clip per prompt × variant (style_id null)")
    pairing: str = _opt("product", "'product': every prompt × every style reference; 'random': each prompt × "
                                   "variant with one style reference drawn from the seed (the paper's "
                                   "evaluation pairing)", choices=("product", "random"))


@dataclass(frozen=True)
class TransferConfig(JobConfig):
    """A transfer job: every source clip restyled by every style reference (DDIM inversion)."""

    out: str = _opt("out/transfer", "where the shards go: a local path or an fsspec URL")
    source: str = _opt(EMBEDDED, "clips to restyle: a HumanML3D directory, a .npy folder, Parquet shards "
                                 "(any clip library), or 'embedded' (the corpus's HumanML3D test split)")
    source_split: str | None = _opt(None, "HumanML3D split of the source (none: every clip; for 'embedded' "
                                          "the test split)")
    sources: int | None = _opt(None, "take only the first N source clips (none: all)", min=1)
    text: str | None = _opt(None, "target text for every clip (none: the clip's own caption where known, "
                                  "else '')", empty_ok=True)


# ---------------------------------------------------------------------------------------------- checks

@functools.lru_cache(maxsize=None)
def field_hints(cls: type) -> dict[str, Any]:
    """Each field's type of a config (or ``SamplerConfig``) class, resolved."""
    # The annotations are strings (postponed evaluation); resolve them once per class.
    return typing.get_type_hints(cls)


def split_optional(hint: Any) -> tuple[Any, bool]:
    """``int | None`` -> ``(int, True)``; ``int`` -> ``(int, False)``."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(hint))
    return hint, False


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def type_words(base: Any, optional: bool) -> str:
    """What a field of type ``base`` takes, in words (``"an integer or null"``), for error messages."""
    words = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}[base]
    return words + (" or null" if optional else "")


def _check_value(value: Any, hint: Any, f: dataclasses.Field | None, key: str, source: str) -> Any:
    """``value`` checked against a field's type and bounds, normalised; else ``InputError``.

    Ints may come as integral floats (``2.0``: YAML and TOML users write them), floats as ints;
    booleans must be booleans (``1`` is not ``true``); ``None`` only where the field is optional.
    """
    base, optional = split_optional(hint)
    meta = f.metadata if f is not None else {}
    expected = type_words(base, optional)

    def bad(what: str = expected) -> InputError:
        return InputError(source, "bad config value", field=key, expected=what, found=_describe(value))

    if value is None:
        if optional:
            return None
        raise bad()
    if base is bool:
        if not isinstance(value, bool):
            raise bad()
        return value
    if base is str:
        if not isinstance(value, str):
            raise bad()
        if not value and not meta.get("empty_ok", False):
            raise bad(what="a non-empty string" + (" or null" if optional else ""))
        if meta.get("choices") and value not in meta["choices"]:
            raise bad(what="one of " + ", ".join(repr(c) for c in meta["choices"]))
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise bad()
    if not math.isfinite(value):
        raise bad(what="a finite " + expected.removeprefix("an ").removeprefix("a "))
    if base is int:
        # numpy integers and integral floats are ints; 2.5 is not.
        if not isinstance(value, numbers.Integral) and not float(value).is_integer():
            raise bad()
        value = int(value)
    elif base is float:
        value = float(value)
    low, high = meta.get("min"), meta.get("max")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise bad(what=f"{expected.removesuffix(' or null')} {bounds}")
    return value


def _check_sampler(value: Any, source: str) -> SamplerConfig:
    if not isinstance(value, SamplerConfig):
        raise InputError(source, "bad config value", field=SAMPLER, expected="a SamplerConfig",
                         found=type(value).__name__)
    return value


_SAMPLER_KEY = re.compile(r"SamplerConfig\.(\w+)")


def _sampler_error(exc: ValueError, values: Mapping[str, Any], origin: Callable[[str], str]) -> InputError:
    """SamplerConfig's own ``ValueError`` as an ``InputError`` naming the sampler key it is about."""
    text = str(exc)
    match = _SAMPLER_KEY.search(text)
    if match:
        key = match.group(1)
    elif "guidance window" in text:
        key = "guidance_start" if "guidance_start" in values else "guidance_end"
    else:
        key = next(iter(values), "steps")
    return InputError(origin(f"{SAMPLER}.{key}"), "bad sampler setting", field=f"{SAMPLER}.{key}",
                      expected="a value SamplerConfig accepts", found=text)


# ---------------------------------------------------------------------------------------------- building

# One layer of settings (defaults < file < overrides): the mapping, and where each key came from.
Layer = tuple[Mapping[str, Any], Callable[[str], str]]


def _unknown(key: object, valid: list[str], source: str, where: str = "") -> InputError:
    close = difflib.get_close_matches(str(key), valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return InputError(source, f"unknown {where}key{hint}", field=str(key),
                      expected="one of " + ", ".join(valid), found=repr(key))


def _flatten(layer: Layer, names: list[str], sampler_names: list[str]) -> tuple[dict, dict]:
    """Split one layer into top-level values and sampler values (from ``sampler: {...}`` or ``sampler.k``)."""
    data, origin = layer
    top: dict[str, Any] = {}
    sampler: dict[str, Any] = {}
    for key, value in data.items():
        if key == SAMPLER:
            if isinstance(value, SamplerConfig):
                value = value.to_dict()
            if not isinstance(value, Mapping):
                raise InputError(origin(SAMPLER), "bad config value", field=SAMPLER,
                                 expected="a mapping of sampler settings", found=_describe(value))
            for sub, sub_value in value.items():
                if sub not in sampler_names:
                    raise _unknown(sub, sampler_names, origin(f"{SAMPLER}.{sub}"), "sampler ")
                sampler[sub] = sub_value
        elif isinstance(key, str) and key.startswith(SAMPLER + "."):
            sub = key[len(SAMPLER) + 1:]
            if sub not in sampler_names:
                raise _unknown(sub, sampler_names, origin(key), "sampler ")
            sampler[sub] = value
        elif key in names:
            top[key] = value
        else:
            raise _unknown(key, names + [SAMPLER], origin(str(key)))
    return top, sampler


def build_config(cls: type[C], layers: list[Layer]) -> C:
    """Merge layers (later wins, the sampler key by key), check every value, construct ``cls``."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name != SAMPLER}
    names = list(fields)
    sampler_fields = {f.name: f for f in dataclasses.fields(SamplerConfig)}
    sampler_names = list(sampler_fields)
    hints, sampler_hints = field_hints(cls), field_hints(SamplerConfig)
    top: dict[str, Any] = {}
    sampler: dict[str, Any] = {}
    origins: dict[str, str] = {}
    for layer in layers:
        layer_top, layer_sampler = _flatten(layer, names, sampler_names)
        origin = layer[1]
        for key, value in layer_top.items():
            top[key] = _check_value(value, hints[key], fields[key], key, origin(key))
            origins[key] = origin(key)
        for key, value in layer_sampler.items():
            dotted = f"{SAMPLER}.{key}"
            sampler[key] = _check_value(value, sampler_hints[key], None, dotted, origin(dotted))
            origins[dotted] = origin(dotted)
    try:
        sampler_cfg = SamplerConfig(**sampler)
    except ValueError as exc:
        raise _sampler_error(exc, sampler, lambda k: origins.get(k, cls.__name__)) from None
    return cls(**top, sampler=sampler_cfg)


# ---------------------------------------------------------------------------------------------- identity

def _flat(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


_ABSENT = "<absent>"


def identity_diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """What differs between two identities, one ``"key: old -> new"`` line per key (nested keys dotted).

    Values are shown as JSON (``"prompts: 10 -> 20"``, ``'prompt_split: "test" -> null'``); a key only
    one side has shows ``<absent>`` on the other. Empty when the identities agree.
    """
    fa, fb = _flat(a), _flat(b)
    lines = []
    for key in list(fa) + [k for k in fb if k not in fa]:
        if key not in fb or key not in fa or fa[key] != fb[key]:
            old = json.dumps(fa[key]) if key in fa else _ABSENT
            new = json.dumps(fb[key]) if key in fb else _ABSENT
            lines.append(f"{key}: {old} -> {new}")
    return lines
