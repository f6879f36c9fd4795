"""Solver options: a typed dataclass config built from presets and a ``{key: value}`` dict.

Every solver keeps its options as fields of a dataclass (the defaults, with a comment
each) and its presets as dicts overriding those defaults; :func:`build_config` is the one
builder (preset, then options, then bounds), so every solver accepts the same value forms and
rejects bad ones with the same one-line messages:

    option 'widht': unknown (known: width, depth, ...)
    option epochs = 'many': expected int

Values come from Python callers or from ``--option KEY=VALUE`` (parsed as JSON when it
parses, else a string; :func:`mintex.run.cli.parse_options`).  Accepted forms, by the type of
the field's default: bool — true/false, or the strings true/false/yes/no/1/0; int — an
integer, an integral float or a numeric string; float — a number or a numeric string;
tuple — a list or a single number (floats); str — a string (or a number, kept as its text).
"""

from __future__ import annotations

import dataclasses

import numpy as np

_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


def coerce(value, default):
    """``value`` converted to the type of ``default``; TypeError / ValueError if it is not of that kind."""
    if isinstance(default, bool):
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, (int, np.integer)) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
            return value.lower() in _TRUE
        raise TypeError
    if isinstance(value, (bool, np.bool_)):  # True is an int to Python, never a number here
        raise TypeError
    if isinstance(default, int):
        if isinstance(value, (int, np.integer)):
            return int(value)  # exact, however large
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        number = float(value)
        if number != int(number):
            raise ValueError
        return int(number)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, tuple):
        return tuple(float(v) for v in (value if isinstance(value, (list, tuple)) else [value]))
    if isinstance(default, str):
        if isinstance(value, str):
            return value
        if isinstance(value, (int, float, np.number)):  # --option curve=2024 parses as a JSON number
            return str(value)
        raise TypeError
    return type(default)(value)


class OptionError(ValueError):
    """An invalid solver option: the user's input, not a solver failure (``mintex.solve`` exits 2)."""


def apply_options(cfg, options: dict | None, skip=(), context: str = ""):
    """Set the dataclass instance ``cfg``'s fields from ``options`` and return it.  Keys in
    ``skip`` are left alone (the caller handles them); an unknown key or a value of the wrong
    kind raises OptionError (a ValueError) with a one-line message (``context`` goes after "unknown", e.g.
    " for preset fast")."""
    names = [f.name for f in dataclasses.fields(cfg)]
    for key, value in (options or {}).items():
        if key in skip:
            continue
        if key not in names:
            raise OptionError(f"option {key!r}: unknown{context} (known: {', '.join([*skip, *names])})")
        default = getattr(cfg, key)
        try:
            setattr(cfg, key, coerce(value, default))
        except (TypeError, ValueError, OverflowError):
            raise OptionError(f"option {key} = {value!r}: expected {type(default).__name__}") from None
    return cfg


def build_config(config_class, presets: dict[str, dict], preset: str, options: dict | None, *, bounds=None,
                 skip=(), context: str = "", owner: str = ""):
    """The one builder of a solver's config: ``config_class`` with the overrides ``presets[preset]``, then
    ``options`` (:func:`apply_options`), then every field named in ``bounds`` checked (:func:`check_at_least`).
    OptionError for an unknown preset, an unknown key, a value of the wrong kind or one out of range
    (``owner``, the solver's name, goes into the unknown-preset message)."""
    if preset not in presets:
        raise OptionError(f"preset {preset!r}: {f'{owner} has presets' if owner else 'choose from'} "
                          f"{', '.join(presets)}")
    cfg = apply_options(config_class(**presets[preset]), options, skip=skip, context=context)
    check_at_least(cfg, bounds or {})
    return cfg


def check_at_least(cfg, bounds: dict) -> None:
    """OptionError unless every field of ``cfg`` named in ``bounds`` (name -> smallest allowed
    value; names the config lacks are ignored) is at least its bound."""
    for key, low in bounds.items():
        value = getattr(cfg, key, low)
        if value < low:
            raise OptionError(f"option {key} = {value!r}: must be >= {low}")


def check_choice(key: str, value, choices) -> None:
    """OptionError unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise OptionError(f"option {key} = {value!r}: choose {', '.join(map(str, choices[:-1]))} or {choices[-1]}"
                         if len(choices) > 1 else f"option {key} = {value!r}: must be {choices[0]}")
