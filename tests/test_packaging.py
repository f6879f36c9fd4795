"""One way to import: a built wheel and a second checkout each run their own mintex and baselines.

The wheel is built from this checkout (no build isolation: the installed setuptools), installed without its
dependencies into a fresh virtual environment that borrows them from the running one, and run from a folder
outside the checkout.  The second checkout is a copy of mintex/ and baselines/ with a marker in its
collocation solver; run from there, the registry must list the marker.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAIR = {"workspace": [[-15, 15], [-15, 15]], "speed": 10.0, "lam": 0.0, "field": "paper-static",
        "start": [-10.0, -10.0], "goal": [10.0, 8.0], "box_constraint": False}
WHERE = ("import mintex, baselines, mintex.problem.presets as p; print(mintex.__file__); "
         "print(baselines.__file__); print(len(p.paper_results()['loss_weights']))")


def _run(python, args, cwd, **kw):
    return subprocess.run([str(python), *args], cwd=cwd, capture_output=True, text=True, timeout=600, **kw)


@pytest.mark.slow
def test_the_wheel_installs_and_solves_outside_the_checkout(tmp_path):
    dist = tmp_path / "dist"
    build = _run(sys.executable, ["-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                                  str(dist), str(ROOT)], tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(dist.glob("mintex-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(_run(py, ["-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path)
                .stdout.strip())
    # the dependencies from the running environment (a path, not a site dir: its editable-install hooks stay off)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = _run(sys.executable, ["-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
                tmp_path)
    if inst.returncode != 0 and "no such option: --python" in inst.stderr:  # pip < 22.3
        inst = _run(sys.executable, ["-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                    tmp_path)
    assert inst.returncode == 0, inst.stderr[-2000:]
    away = tmp_path / "elsewhere"
    away.mkdir()
    where = _run(py, ["-c", WHERE], away)
    assert where.returncode == 0, where.stderr[-2000:]
    mintex_file, baselines_file, kinds = where.stdout.split()
    assert Path(mintex_file).is_relative_to(site) and Path(baselines_file).is_relative_to(site)
    assert kinds == "2"  # the package data (mintex/problem/data/*.json) is in the wheel
    listing = _run(py, ["-m", "mintex.solve", "--list"], away)
    assert listing.returncode == 0, listing.stderr[-2000:]
    names = {line.split()[0] for line in listing.stdout.splitlines() if line.strip()}
    assert {"collocation", "reference", "shooting-scipy", "ponn", "pinn", "pinn-shooting"} <= names
    (away / "pair.json").write_text(json.dumps(PAIR))
    solved = _run(py, ["-m", "mintex.solve", "pair.json", "--solver", "collocation", "--preset", "fast"], away)
    assert solved.returncode == 0, solved.stderr[-2000:]
    row = json.loads(solved.stdout)
    assert row["status"] == "ok" and row["feasible"]


def test_a_second_checkout_runs_its_own_code(tmp_path):
    other = tmp_path / "worktree"
    for pkg in ("mintex", "baselines"):
        shutil.copytree(ROOT / pkg, other / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    solver = other / "baselines" / "collocation.py"
    text = solver.read_text()
    marked = text.replace('description = "', 'description = "SECOND-CHECKOUT ', 1)
    assert marked != text
    solver.write_text(marked)
    where = _run(sys.executable, ["-c", WHERE], other)
    assert where.returncode == 0, where.stderr[-2000:]
    mintex_file, baselines_file, _ = where.stdout.split()
    assert Path(mintex_file).is_relative_to(other) and Path(baselines_file).is_relative_to(other)
    listing = _run(sys.executable, ["-m", "mintex.solve", "--list"], other)
    assert listing.returncode == 0, listing.stderr[-2000:]
    line = next(x for x in listing.stdout.splitlines() if x.startswith("collocation"))
    assert "SECOND-CHECKOUT" in line
    # and this checkout still runs its own
    mine = _run(sys.executable, ["-m", "mintex.solve", "--list"], ROOT)
    assert "SECOND-CHECKOUT" not in mine.stdout
