"""benchmarks/pooled_best.py refuses what it cannot read with one line and exit 2."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(*args):
    return subprocess.run([sys.executable, "benchmarks/pooled_best.py", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def test_a_folder_that_is_no_run_is_refused(tmp_path):
    proc = run(str(tmp_path))
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and "no pairs.json" in proc.stderr


def test_a_missing_with_file_is_refused(tmp_path):
    (tmp_path / "pairs.json").write_text("[]")
    proc = run(str(tmp_path), "--with", str(tmp_path / "nope.csv"))
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0
    assert "nope.csv: no such file" in proc.stderr
