"""Which code made a run's rows: the code identity of a session, and the rule for resuming under other code.

    code = code_identity()            # {"source_hash", "commit", "dirty", "versions"}
    changes = code_changes(stored, code)   # [] when the same code would continue the run

``source_hash`` is the SHA-256 of every source and data file of the imported ``mintex`` and ``baselines``
packages (relative path and content), so it identifies the code whether it runs from a checkout, a second
worktree or an installed wheel; ``commit`` and ``dirty`` say where a checkout stood (None outside git);
``versions`` the packages the numbers depend on.  A run folder records one entry per session
(``config.json`` ``sessions``); each row names its session.  ``python -m mintex.compare --resume`` refuses
to continue a run under other code, naming what changed, unless ``--resume-any-code`` is given, and then
the report says which rows came from which code.
"""

from __future__ import annotations

import hashlib
import subprocess
import time
from pathlib import Path

# The packages whose versions change numbers (a resume under another version of one of these is other code).
NUMERIC_PACKAGES = ("numpy", "scipy", "torch", "casadi", "gekko", "scikit-fmm")


def _package_roots() -> list[Path]:
    import baselines
    import mintex

    return [Path(mintex.__file__).parent, Path(baselines.__file__).parent]


def source_hash(parts: tuple[str, ...] = ()) -> str:
    """SHA-256 over the .py and .json files of the mintex and baselines packages, or of the mintex
    subpackages ``parts`` alone (e.g. ("physics", "problem"): the code that scores)."""
    h = hashlib.sha256()
    roots = [_package_roots()[0] / p for p in parts] if parts else _package_roots()
    for root in roots:
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".json") and p.is_file()):
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\n".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


SCORING = ("physics", "problem")  # the evaluator and the problem it scores on: rows scored by other code differ


def _git(*args: str) -> str | None:
    root = _package_roots()[0].parent
    try:
        p = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return p.stdout.strip() if p.returncode == 0 else None


def code_identity() -> dict:
    """The running code: source hash, git commit and dirty flag (of mintex/ and baselines/; None outside a
    checkout) and the versions of NUMERIC_PACKAGES."""
    from mintex.run.io import package_versions

    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--", "mintex", "baselines") if commit else None
    versions = package_versions()
    return {"source_hash": source_hash(), "scoring_hash": source_hash(SCORING), "commit": commit,
            "dirty": None if status is None else bool(status),
            "versions": {k: versions.get(k) for k in NUMERIC_PACKAGES}}


def scoring_of(config: dict) -> set:
    """The scoring-code hashes of a run's sessions ({None} for a run that recorded none)."""
    sessions = config.get("sessions") or []
    return {s.get("code", {}).get("scoring_hash") for s in sessions} or {None}


def code_changes(stored: dict | None, current: dict) -> list[str]:
    """What differs between a run's recorded code and ``current`` (empty: the same code)."""
    if not stored or not stored.get("source_hash"):
        return ["the run records no code identity (it was made before mintex recorded one)"]
    out = []
    if stored["source_hash"] != current["source_hash"]:
        where = f"commit {str(stored.get('commit'))[:10]}{' (dirty)' if stored.get('dirty') else ''} -> " \
                f"{str(current.get('commit'))[:10]}{' (dirty)' if current.get('dirty') else ''}"
        out.append(f"the source differs ({where})")
    old, new = stored.get("versions") or {}, current.get("versions") or {}
    out += [f"{k} {old.get(k)} -> {new.get(k)}" for k in NUMERIC_PACKAGES if old.get(k) != new.get(k)]
    return out


def new_session(sessions: list[dict], command: str, code: dict) -> dict:
    """The next session's record (its index is the row's ``session``)."""
    return {"session": len(sessions), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": command, "code": code}


def session_summary(config: dict, rows: list[dict]) -> str | None:
    """One line for the report where a run's rows come from more than one session: per session its commit
    and row count, and whether their code differs; None for a single session (or an old run)."""
    sessions = config.get("sessions") or []
    if len(sessions) < 2:
        return None
    counts = {s["session"]: sum(r.get("session") == s["session"] for r in rows) for s in sessions}
    hashes = {s["code"].get("source_hash") for s in sessions}
    parts = [f"{s['session']}: {counts[s['session']]} rows, commit {str(s['code'].get('commit'))[:10]}"
             f"{' (dirty)' if s['code'].get('dirty') else ''}, {s['started']}" for s in sessions]
    same = "the same code" if len(hashes) == 1 else "**different code** (resumed with --resume-any-code)"
    return f"sessions ({same}): " + "; ".join(parts)
