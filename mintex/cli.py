"""Shared command-line plumbing: one-line errors and exit code 2 for invalid input.

Every ``python -m mintex.<command>`` wraps its ``main`` with :func:`run_main`:
invalid input (bad options, bad files, bad problem specs) prints one line
``<prog>: error: <message>`` on stderr and exits 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from mintex.problem import ProblemError

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2


class UsageError(ValueError):
    """Invalid command-line input."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message (no usage dump) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(message)


def run_main(main, argv=None, prog: str = "mintex") -> int:
    try:
        return int(main(argv) or 0)
    except (UsageError, ProblemError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def parse_options(pairs: list[str] | None) -> dict:
    """``KEY=VALUE`` pairs (VALUE parsed as JSON when it parses, else kept as a string)."""
    import json

    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise UsageError(f"--option {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out
