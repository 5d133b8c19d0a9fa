"""Settings from ``KEY=VALUE`` strings, as the command line and the benchmark scripts take them."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import TypeVar

from camp_warp.errors import InputError

T = TypeVar("T")


def parse_value(kinds: set[str], raw: str):
    """``raw`` read as the field type named by ``kinds`` (the names in its annotation, e.g. {"int", "None"}):
    "none" for None where the type allows it; true/false/1/0 for a bool; Python's int and float syntax otherwise.
    Raises ValueError where ``raw`` reads as none of them."""
    if "None" in kinds and raw.strip().lower() == "none":
        return None
    if "bool" in kinds:
        if raw.strip().lower() not in ("true", "false", "1", "0"):
            raise ValueError(raw)
        return raw.strip().lower() in ("true", "1")
    if "int" in kinds:
        try:
            return int(raw)
        except ValueError:
            if "float" not in kinds:
                raise
    if "float" in kinds:
        return float(raw)
    if "str" in kinds:
        return raw
    raise ValueError(raw)


def replace_from_strings(obj: T, items: Iterable[str], flag: str = "--set") -> T:
    """A copy of the dataclass ``obj`` with each ``KEY=VALUE`` of ``items`` applied.

    Raises:
        InputError: a key that is not a field, or a value that does not read as the field's type.
    """
    # Each field's type as the names in its annotation (``from __future__ import annotations`` keeps them as text).
    fields = {f.name: {t.strip() for t in str(f.type).split("|")} for f in dataclasses.fields(obj)}
    values = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in fields:
            raise InputError(f"{flag} {item!r}: expected key=value with key one of {sorted(fields)}")
        kinds = fields[key]
        if not kinds & {"bool", "int", "float", "str"}:
            raise InputError(f"{flag} {item!r}: {key} is a {' | '.join(sorted(kinds))}, which this flag cannot set")
        try:
            values[key] = parse_value(kinds, raw)
        except ValueError as e:
            raise InputError(f"{flag} {item!r}: {raw!r} is not a valid {' or '.join(sorted(kinds))}") from e
    return dataclasses.replace(obj, **values)
