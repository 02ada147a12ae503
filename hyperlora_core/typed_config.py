"""The one mechanism behind every typed config of the package (docs/design.md §2).

A config is a frozen dataclass that inherits :class:`TypedConfig`. It gets, from here only:

- ``to_dict()``: plain JSON data (nested configs as dicts, tuples as lists);
- ``from_dict(d)``: the inverse, refusing a non-mapping or an unknown key by name (a typo in a
  hand-edited file must never be ignored), building nested configs and turning JSON lists back into
  tuples where the default is a tuple;
- ``replace(**changes)``: a copy with fields changed, validated again;
- the checks its ``__post_init__`` calls (:func:`check`, :func:`positive_ints`, :func:`non_negative`,
  :func:`one_of`), which raise :class:`~hyperlora_core.errors.InputError` naming the class and the field.

The job configs (``pipeline/config.py``) are TypedConfigs too; they override ``from_dict`` to coerce
values the way a YAML file or a flag gives them, and their command-line flags come from field metadata
(``pipeline/config_io.py``).
"""
from __future__ import annotations

import dataclasses
import typing
from typing import Any, Mapping, TypeVar

from .errors import InputError

C = TypeVar("C", bound="TypedConfig")

__all__ = ["TypedConfig", "check", "positive_ints", "non_negative", "one_of"]


def _plain(value: Any) -> Any:
    if isinstance(value, TypedConfig):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class TypedConfig:
    """Mixin for frozen config dataclasses: ``to_dict`` / ``from_dict`` / ``replace``.

    ``WRITTEN_WHEN_SET`` names fields added after configs of the class were published: ``to_dict`` leaves each
    out while it holds its default, so a file written before the field existed (and the content hash made from
    it) is what the same config writes now; ``from_dict`` gives the default back for a missing key.
    """

    WRITTEN_WHEN_SET: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)  # type: ignore[arg-type]
                if not (f.name in self.WRITTEN_WHEN_SET and getattr(self, f.name) == _default(f))}

    def replace(self: C, **changes: Any) -> C:
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    @classmethod
    def from_dict(cls: type[C], d: Any, source: str | None = None) -> C:
        source = source or cls.__name__
        if not isinstance(d, Mapping):
            raise InputError(source, "config is not a mapping", expected="a JSON object", found=type(d).__name__)
        fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        extra = sorted(set(d) - set(fields))
        if extra:
            raise InputError(source, "unknown config keys", field=extra[0], expected=f"a subset of {sorted(fields)}",
                             found=str(extra))
        hints = typing.get_type_hints(cls)
        kwargs = {}
        for name, value in d.items():
            kind = hints.get(name)
            if isinstance(kind, type) and issubclass(kind, TypedConfig):
                value = kind.from_dict(value, f"{source}.{name}")
            elif isinstance(value, list) and isinstance(_default(fields[name]), tuple):
                value = tuple(value)  # JSON has no tuples
            kwargs[name] = value
        return cls(**kwargs)


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def check(cond: bool, config: Any, field: str, expected: str, problem: str = "invalid config value") -> None:
    """Raise an InputError naming ``config``'s class and ``field`` (with its value) unless ``cond``."""
    if not cond:
        raise InputError(type(config).__name__, problem, field=field, expected=expected,
                         found=repr(getattr(config, field, None)))


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def positive_ints(config: Any, *fields: str) -> None:
    for f in fields:
        check(_is_int(getattr(config, f)) and getattr(config, f) > 0, config, f, "a positive int")


def non_negative(config: Any, *fields: str) -> None:
    for f in fields:
        v = getattr(config, f)
        check(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0, config, f, "a number >= 0")


def one_of(config: Any, field: str, choices: tuple[Any, ...]) -> None:
    check(getattr(config, field) in choices, config, field, " or ".join(repr(c) for c in choices))
