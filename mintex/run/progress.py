"""What a benchmark run shows its user: the progress bar while it runs and the summary when it ends.

:class:`Progress` draws a tqdm bar (on a terminal only, unless forced) with the running success
counts per solver; :func:`print_summary` prints one line per solver label after the run (skipped
solvers say so, and why).  Used by :mod:`mintex.compare`.

See docs/benchmark.md (``python -m mintex.compare``).
"""

from __future__ import annotations

import sys

import numpy as np

from mintex.run.rows import skip_note


class Progress:
    """tqdm bar with ETA and running success counts (ok and feasible / finished) per solver.
    ``enabled``: True draws it, False does not, None only when stderr is a terminal (tqdm's
    ``disable=None``: no carriage-return frames in a log file)."""

    def __init__(self, total: int, names, known: list[dict], enabled: bool | None, desc: str):
        self.names = names
        self.done = {n: 0 for n in names}
        self.good = {n: 0 for n in names}
        for r in known:
            self._count(r)
        self.bar, self.desc = None, desc
        if enabled is not False:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="solve", file=sys.stderr, mininterval=0.5,
                            dynamic_ncols=True, disable=None if enabled is None else False)
            if self.bar.disable:
                self.bar = None
            else:
                self._postfix()

    def _count(self, r):
        self.done[r["solver"]] += 1
        self.good[r["solver"]] += int(r["status"] == "ok" and bool(r["feasible"]))

    def _postfix(self):
        self.bar.set_postfix_str(" ".join(f"{n} {self.good[n]}/{self.done[n]}" for n in self.names))

    def update(self, row):
        self._count(row)
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()

    def now(self, trial: int, solver: str, repeat: int = 0) -> None:
        """Show what runs now (a first solve includes the solver's build, which can take minutes)."""
        if self.bar is not None:
            more = f" repeat {repeat}" if repeat else ""
            self.bar.set_description_str(f"{self.desc} trial {trial} {solver}{more}")

    def close(self):
        if self.bar is not None:
            self.bar.close()


def print_summary(rows, names, path, config=None) -> None:
    print(f"{len(rows)} rows in {path / 'results.jsonl'}")
    repeats = (config or {}).get("repeats", 1)
    for n in names:
        mine = [r for r in rows if r["solver"] == n]
        good = [r for r in mine if r["status"] == "ok" and r["feasible"]]
        walls = [r["wall_time_s"] for r in good if r["wall_time_s"] is not None]
        cpus = [r["cpu_s"] for r in good if r.get("cpu_s") is not None]
        med = f"{np.median(walls):.3g} s" if walls else "-"
        cpu = f"{np.median(cpus):.3g} s" if cpus else "-"
        note = ""
        if repeats > 1:
            k = (config or {}).get("solver_repeats", {}).get(n, 1)
            note = f"  ({k} repeats)" if k > 1 else "  (deterministic: 1 repeat)"
        skipped = skip_note(mine)  # skipped rows are no failures: say so, and why
        if mine and all(r.get("skipped") for r in mine):
            print(f"  {n:16s} {skipped}{note}")
            continue
        skipped = f"; {skipped}" if skipped else ""
        print(f"  {n:16s} ok+feasible {len(good)}/{len(mine)}  median wall {med}  median CPU {cpu}{note}{skipped}")
    print(f"report: python -m mintex.report {path}")
