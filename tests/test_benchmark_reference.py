"""benchmarks/_reference.py: the comparison solver of the PINN benchmarks and its cache file
(keys of both scripts' old caches are read; build failures are not cached)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import tests.fake_solvers  # noqa: E402,F401 - registers the fake solvers in this process
from benchmarks import _reference as ref  # noqa: E402
from mintex.problem.spec import Field, Problem  # noqa: E402

WS = ((-15.0, 15.0), (-15.0, 15.0))
BASE = Problem(WS, 10.0, 0.0, Field("static", (), 1.0, 5.0), (-5.0, 0.0), (5.0, 0.0))
STARTS = np.array([[-5.0, 0.0], [1.25, -3.5]])
GOALS = np.array([[5.0, 0.0], [-7.0, 9.0]])


def test_cache_reads_old_keys_and_writes_the_shared_key(tmp_path, monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")  # for the solver's child process
    h = ref.field_hash(BASE.field)
    old = {"cost": 1.5, "feasible": True, "wall_s": 0.1, "status": "ok"}  # an entry as pinn.py wrote it
    legacy = f"fake-line|{h[:12]}|-5,0,5,0"
    cache = tmp_path / "cache.json"
    cache.write_text(json.dumps({legacy: old}))
    out = ref.reference_results("fake-line", BASE, STARTS, GOALS, 60.0, str(cache))
    assert out[0] == old  # cached: not solved again
    assert out[1]["status"] == "ok" and out[1]["feasible"] and out[1]["excursion"] == 0.0
    assert out[1]["clearance"] == pytest.approx(6.0)  # the line from (1.25, -3.5) to (-7, 9): 6 m below the top
    assert out[1]["cost"] == pytest.approx(np.hypot(*(GOALS[1] - STARTS[1])) / 10.0, rel=1e-9)
    assert out[1]["cpu_s"] is not None and out[1]["wall_s"] > 0
    stored = json.loads(cache.read_text())
    key0, key1 = (ref.cache_key("fake-line", h, s, g) for s, g in zip(STARTS, GOALS))
    assert key0 == f"fake-line|{h[:10]}|-5,0|5,0"  # the key conditioned.py always wrote
    assert stored[legacy] == stored[key0] == old and stored[key1] == out[1]


def test_build_failure_exits_or_fails_uncached(tmp_path, monkeypatch):
    monkeypatch.setenv("MINTEX_SOLVERS", "tests.fake_solvers")
    cache = tmp_path / "cache.json"
    out = ref.reference_results("fake-buildfail", BASE, STARTS, GOALS, 60.0, str(cache),
                                exit_on_build_error=False)
    assert [r["status"] for r in out] == ["failed", "failed"] and not any(r["feasible"] for r in out)
    assert "fake build failure" in out[0]["message"] and not cache.exists()
    with pytest.raises(SystemExit, match="build failed"):
        ref.reference_results("fake-buildfail", BASE, STARTS, GOALS, 60.0, str(cache))


def test_pick_reference():
    assert ref.pick_reference("fake-line") == "fake-line"
    with pytest.raises(SystemExit, match="not available"):
        ref.pick_reference("no-such-solver")
