"""Reading problems from files, text and command-line field specs: where user input becomes a Problem.

A problem file is UTF-8 JSON text of at most :data:`MAX_FILE_BYTES` holding one object (README
"File format"). Its ``"field"`` may name a preset (:mod:`mintex.problem.presets`); the loader resolves the
name into the field's object form before :meth:`mintex.problem.spec.Problem.from_json` validates it, so
the data model knows one form only. Every failure is one :class:`~mintex.problem.spec.ProblemError`
line that starts with the file name: unreadable, not UTF-8, empty, malformed or too deeply nested
JSON, not an object, or an invalid value (named by its key path, e.g. ``field.rbf[2].Lambda``).
The command-line tools turn it into exit status 2 (:func:`mintex.run.cli.run_main`).

    >>> from mintex.problem.loader import load_problem
    >>> prob = load_problem("problem.json")
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mintex.problem.gridmaps import load_values
from mintex.problem.presets import field_preset, paper_problem, problem_preset
from mintex.problem.spec import Field, Problem, ProblemError

MAX_FILE_BYTES = 2**20  # a problem with the most peaks allowed (MAX_PEAKS) is about 20 kB of JSON; a large
# gridded field keeps its values in a sibling file (mintex.problem.gridmaps.MAX_VALUES_BYTES)
# Integer literals longer than this are far beyond MAX_MAGNITUDE: they are kept by their order of
# magnitude only (Python refuses to convert decimal strings of over 4300 digits at all).
_LONG_INT_DIGITS = 400
_JSON_KINDS = {list: "an array", str: "a string", bool: "a boolean", type(None): "null",
               int: "a number", float: "a number"}


def _parse_int(text: str) -> int:
    if len(text) <= _LONG_INT_DIGITS:
        return int(text)
    negative = text.startswith("-")
    return (-1 if negative else 1) * 10 ** (len(text) - 1 - negative)


def _source(path: str | Path) -> str:
    """A file name fit for a one-line message."""
    text = str(path)
    return text if text.isprintable() else ascii(text)


def _prefixed(source: str | None, exc: ProblemError) -> ProblemError:
    return ProblemError(f"{source}: {exc}") if source else exc


def _not_an_object(obj: Any, what: str) -> ProblemError:
    return ProblemError(f"expected a JSON object ({what}), not {_JSON_KINDS.get(type(obj), 'a value')}")


def parse_json(data: bytes | str, source: str) -> Any:
    """The JSON value of a file's bytes (UTF-8) or text; ProblemError naming ``source`` otherwise."""
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProblemError(f"{source}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} "
                               f"at offset {exc.start})") from None
    if not data.strip(" \t\r\n"):
        raise ProblemError(f"{source}: empty; expected a JSON object")
    try:
        return json.loads(data, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise ProblemError(f"{source}: malformed JSON ({exc.msg} at line {exc.lineno} "
                           f"column {exc.colno})") from None
    except RecursionError:
        raise ProblemError(f"{source}: malformed JSON (nested too deeply)") from None


def read_json(path: str | Path) -> Any:
    """The JSON value of a file, read with bounded memory; ProblemError naming the file otherwise."""
    source = _source(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ProblemError(f"{source}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ProblemError(f"{source}: larger than {MAX_FILE_BYTES // 1024} KiB, the most a problem file may be")
    return parse_json(data, source)


def _with_values_file(field: Any, folder: Path | None, source: str | None) -> Any:
    """A gridded field object whose ``grid.values`` names a file: the file's array in its place (the
    name is relative to ``folder``, the problem file's; text read without a file has no folder)."""
    grid = field.get("grid") if isinstance(field, dict) else None
    if not (isinstance(grid, dict) and isinstance(grid.get("values"), str)):
        return field
    if folder is None:
        return field  # Field.from_json says a file name needs a problem file
    name = grid["values"]
    path = Path(name)
    if path.is_absolute() or ".." in path.parts:
        raise ProblemError(f"field.grid.values = {json.dumps(name)}: must be a path inside the problem "
                           "file's folder")
    values = load_values(folder / path, source or "problem")
    return {**field, "grid": {**grid, "values": values}}


def problem_from_json(obj: Any, source: str | None = None, folder: Path | None = None) -> Problem:
    """The problem of a parsed JSON value, a field preset name resolved and a grid's values file (named
    relative to ``folder``) read; errors start with ``source``."""
    try:
        if not isinstance(obj, dict):
            raise _not_an_object(obj, "a problem")
        if isinstance(obj.get("field"), str):
            obj = {**obj, "field": field_preset(obj["field"], "field").to_json()}
        obj = {**obj, "field": _with_values_file(obj.get("field"), folder, source)} if "field" in obj else obj
        return Problem.from_json(obj)
    except ProblemError as exc:
        raise _prefixed(source, exc) from None


def loads_problem(text: str | bytes, source: str | None = None) -> Problem:
    """The problem of JSON text; errors name ``source`` (JSON syntax errors say "problem" without one)."""
    return problem_from_json(parse_json(text, source or "problem"), source)


def load_problem(path: str | Path) -> Problem:
    """The problem of a JSON file; every failure is a ProblemError that starts with the file name."""
    return problem_from_json(read_json(path), _source(path), Path(path).parent)


def load_field_spec(spec: str, flag: str = "--field") -> tuple[Problem, str]:
    """The problem of a command-line field spec, and a short name for it (for run folders).

    A field preset name gives the paper's problem on that field (a problem preset, ``drift-9``, its own
    problem: :data:`mintex.problem.presets.PROBLEM_PRESETS`). An existing path, or a name
    ending in ``.json``, is read as a JSON file holding a problem, or a field (then placed in the
    paper's problem). Errors start with ``flag`` and the spec."""
    path = Path(spec)
    if not (spec.endswith(".json") or path.exists()):
        fixed = problem_preset(spec)
        return fixed or paper_problem(field_preset(spec, flag)), spec.replace(":", "-")
    source = _source(path)
    try:
        obj = read_json(path)
        if isinstance(obj, dict) and "field" not in obj and ("kind" in obj or "rbf" in obj or "grid" in obj):
            try:
                field = _with_values_file(obj, path.parent, source)
                return paper_problem(Field.from_json(field, "field")), path.stem
            except ProblemError as exc:
                raise _prefixed(source, exc) from None
        if not isinstance(obj, dict):
            raise _prefixed(source, _not_an_object(obj, "a problem or a field"))
        return problem_from_json(obj, source, path.parent), path.stem
    except ProblemError as exc:
        raise ProblemError(f"{flag} {exc}") from None
