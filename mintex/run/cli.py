"""Shared command-line plumbing: one-line errors and exit code 2 for invalid input.

Every ``python -m mintex.<command>`` wraps its ``main`` with :func:`run_main`:
invalid input (bad options, bad files, bad problem specs) prints one line
``<prog>: error: <message>`` on stderr and exits 2, never a traceback; output into a closed pipe
(``python -m mintex.solve --list | head -1``) ends the command quietly with exit status 141, as a Unix
tool killed by SIGPIPE (:func:`closed_pipe_exit`).
"""

from __future__ import annotations

import argparse
import os
import sys

from mintex.problem.spec import ProblemError

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2
EXIT_PIPE = 141  # 128 + SIGPIPE: the shell's status of a tool whose output pipe was closed


class UsageError(ValueError):
    """Invalid command-line input."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message (no usage dump) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(message)


def run_main(main, argv=None, prog: str = "mintex") -> int:
    try:
        try:
            return _run_main(main, argv, prog)
        finally:  # what is still buffered (a short --list, --help) meets a closed pipe here, not at exit
            if sys.stdout is not None:
                sys.stdout.flush()
    except BrokenPipeError as exc:
        return closed_pipe_exit(exc)


def _is_closed_pipe(stream) -> bool | None:
    """Whether ``stream`` is a pipe (or socket) whose reading end has gone: poll reports POLLERR or
    POLLHUP on its writing end.  None where this cannot be told (no poll, no file descriptor)."""
    import select

    try:
        fd = stream.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError and a ValueError
        return None


def closed_pipe_exit(exc: BrokenPipeError) -> int:
    """stdout (or stderr) was closed by its reader (``| head``, ``| true``): point the closed streams at
    /dev/null, so that the interpreter's final flush of what is still buffered does not raise again, and
    return EXIT_PIPE (nothing printed).  A BrokenPipeError from any other pipe is re-raised."""
    streams = [s for s in (sys.stdout, sys.stderr) if s is not None]
    closed = [s for s in streams if _is_closed_pipe(s)]
    if not closed:
        if any(_is_closed_pipe(s) is not None for s in streams):
            raise exc  # stdout and stderr are fine: not a closed output pipe
        closed = streams[:1]  # cannot tell: the usual case, stdout
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for s in closed:
            try:
                os.dup2(devnull, s.fileno())
            except (AttributeError, OSError, ValueError):
                pass
    finally:
        os.close(devnull)
    return EXIT_PIPE


def _run_main(main, argv, prog: str) -> int:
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
