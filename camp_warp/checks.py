"""Checks of scalar settings (options, seeds): a value of the wrong type or range is rejected with an
``InputError`` that names the setting, what it got and what it accepts. Each returns the value as a built-in
``int``, ``float`` or ``bool``, so that NumPy scalars are accepted and stored as built-ins."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from camp_warp.errors import InputError


def integer(name: str, value, low: int = 0, none_ok: bool = False) -> int | None:
    """An integer >= ``low`` (``None`` too where ``none_ok``); bools and 2.0 are not integers."""
    if value is None and none_ok:
        return None
    if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
        also = " or None" if none_ok else ""
        raise InputError(f"{name} must be an integer >= {low}{also}, got {value!r}")
    return int(value)


def real(name: str, value, low: float = 0.0, strict: bool = False, infinite_ok: bool = False,
         none_ok: bool = False) -> float | None:
    """A number >= ``low`` (> ``low`` where ``strict``), finite unless ``infinite_ok``; never NaN."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, Real) and not isinstance(value, bool) and not math.isnan(value)
    if ok:
        value = float(value)
        ok = (value > low if strict else value >= low) and (infinite_ok or math.isfinite(value))
    if not ok:
        bound = f"{'>' if strict else '>='} {low:g}"
        kind = "a number" if infinite_ok else "a finite number"
        also = " or None" if none_ok else ""
        raise InputError(f"{name} must be {kind} {bound}{also}, got {value!r}")
    return value


def flag(name: str, value) -> bool:
    """``True`` or ``False`` (NumPy bools too), not a truthy stand-in such as 1 or "no"."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise InputError(f"{name} must be one of {choices}, got {value!r}")
    return value


def seed(value, name: str = "seed") -> int:
    """A random seed: an integer >= 0 (NumPy's generators take no negative seeds)."""
    return integer(name, value, 0)


def settings(name: str, value, cls):
    """``value`` where it is a ``cls``, the defaults ``cls()`` for None; anything else is rejected (a dict or a
    string would otherwise stand for the defaults, or fail later on a missing attribute)."""
    if value is None:
        return cls()
    if not isinstance(value, cls):
        raise InputError(f"{name} must be a {cls.__name__} (or None for the defaults), got {type(value).__name__} "
                         f"{value!r}")
    return value


def fields(obj, rules: dict) -> None:
    """Applies ``rules`` (field name -> check taking (qualified name, value)) to a frozen dataclass in place."""
    cls = type(obj).__name__
    for key, check in rules.items():
        object.__setattr__(obj, key, check(f"{cls}.{key}", getattr(obj, key)))


def path(name: str, value) -> "Path":
    """A file or folder path (a str or os.PathLike) as a ``Path``; a NUL byte, which no file name can hold and on
    which the operating system's calls fail with a bare ValueError, is refused by name."""
    import os
    from pathlib import Path

    if not isinstance(value, (str, os.PathLike)):
        raise InputError(f"{name} must be a file path (a str or pathlib.Path), got {type(value).__name__} {value!r}")
    text = os.fspath(value)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\x00" in text:
        raise InputError(f"{name} {text!r} holds a NUL byte, which no file name can hold")
    return Path(text)


def named_fields(cls):
    """Class decorator for a dataclass: an unknown keyword, or more positional arguments than it has fields, is an
    ``InputError`` that names the field and lists the valid ones (the generated ``__init__`` raises a bare
    ``TypeError``). Put it above ``@dataclass``; ``dataclasses.replace`` goes through it too."""
    import dataclasses
    import difflib
    import functools

    init = cls.__init__
    names = [f.name for f in dataclasses.fields(cls) if f.init]

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        unknown = [k for k in kwargs if k not in names]
        if unknown:
            close = difflib.get_close_matches(unknown[0], names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise InputError(f"{cls.__name__} has no field {unknown[0]!r}{hint}; its fields are {names}")
        if len(args) > len(names):
            raise InputError(f"{cls.__name__} takes at most {len(names)} values ({names}); got {len(args)} "
                             f"positional arguments")
        init(self, *args, **kwargs)

    cls.__init__ = __init__
    return cls
