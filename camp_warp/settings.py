"""Settings from ``KEY=VALUE`` strings, as the command line and the benchmark scripts take them."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import TypeVar

from camp_warp.errors import InputError

T = TypeVar("T")


def parse_value(default, raw: str):
    """``raw`` read as the type of ``default`` (bool, int, float, str; ``None`` defaults take a number or a word)."""
    if isinstance(default, bool):
        if raw.lower() not in ("true", "false", "1", "0"):
            raise ValueError(raw)
        return raw.lower() in ("true", "1")
    if isinstance(default, int) or (default is None and raw.lstrip("-").isdigit()):
        return int(raw)
    if isinstance(default, float) or default is None:
        try:
            return float(raw)
        except ValueError:
            if default is None and raw.lower() == "none":
                return None
            if isinstance(default, float):
                raise
            return raw
    return raw


def replace_from_strings(obj: T, items: Iterable[str], flag: str = "--set") -> T:
    """A copy of the dataclass ``obj`` with each ``KEY=VALUE`` of ``items`` applied.

    Raises:
        InputError: a key that is not a field, or a value that does not read as the field's type.
    """
    fields = {f.name for f in dataclasses.fields(obj)}
    values = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in fields:
            raise InputError(f"{flag} {item!r}: expected key=value with key one of {sorted(fields)}")
        default = getattr(obj, key)
        if default is not None and not isinstance(default, (bool, int, float, str)):
            raise InputError(f"{flag} {item!r}: {key} holds a {type(default).__name__}, which this flag cannot set")
        try:
            values[key] = parse_value(default, raw)
        except ValueError as e:
            raise InputError(f"{flag} {item!r}: {raw!r} is not a valid {type(default).__name__}") from e
    return dataclasses.replace(obj, **values)
