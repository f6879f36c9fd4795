"""The report: its tables' numbers are checked against the rows; every table and figure exists
and is listed in index.md; invalid run folders exit 2."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mintex.problem.presets import paper_results  # noqa: E402
from mintex.report import build as report  # noqa: E402
from mintex.report import tables  # noqa: E402
from mintex.run.cli import run_main  # noqa: E402

SOLVERS = ["fake-line", "fake-arc", "fake-crash"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    e = dict(os.environ, MINTEX_SOLVERS="tests.fake_solvers",
             PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "mintex.compare", "--field", "paper-static", "--trials", "3",
                        "--preset", "smoke", "--solvers", ",".join(SOLVERS), "--paper-baseline", "fake-line",
                        "--out", str(out), "--no-progress"],
                       cwd=ROOT, env=e, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def rep(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("reports") / "smoke"
    assert report.main([str(run), "--out", str(out)]) == 0
    rows = [json.loads(x) for x in (run / "results.jsonl").read_text().splitlines()]
    return out, rows


def test_rows_for_every_solver_and_trial(rep):
    out, rows = rep
    assert sorted((r["trial"], r["solver"]) for r in rows) == sorted((t, s) for t in range(3) for s in SOLVERS)
    csv = pd.read_csv(out / "results.csv")
    assert len(csv) == len(rows) and {"start_x1", "goal_x2", "delta", "L9", "wall_time_s"} <= set(csv.columns)
    np.testing.assert_allclose(csv["cost"].to_numpy(), [np.nan if r["cost"] is None else r["cost"] for r in rows])


def test_solver_table_matches_rows(rep):
    out, rows = rep
    t = pd.read_csv(out / "table_solvers.csv").set_index("solver")
    for s in SOLVERS:
        mine = [r for r in rows if r["solver"] == s]
        ok = [r for r in mine if r["status"] == "ok"]
        good = [r for r in ok if r["feasible"]]
        assert t.loc[s, "trials"] == 3 and t.loc[s, "ok"] == len(ok)
        assert t.loc[s, "success_rate"] == pytest.approx(len(good) / 3)
        if ok:
            walls = [r["wall_time_s"] for r in ok]
            assert t.loc[s, "wall_median_s"] == pytest.approx(np.median(walls))
            assert t.loc[s, "cpu_median_s"] == pytest.approx(np.median([r["cpu_s"] for r in ok]))
            assert t.loc[s, "wall_p90_s"] == pytest.approx(np.percentile(walls, 90))
            d = [r["delta"] for r in ok]
            assert t.loc[s, "delta_mean"] == pytest.approx(np.mean(d))
            assert t.loc[s, "delta_max"] == pytest.approx(np.max(d))
            assert t.loc[s, "miss_median_m"] == pytest.approx(np.median([r["terminal_miss"] for r in ok]))
        else:
            assert np.isnan(t.loc[s, "wall_median_s"]) and np.isnan(t.loc[s, "cpu_median_s"])
    for trial in range(3):  # delta is against the trial's best feasible cost
        assert min(r["delta"] for r in rows if r["trial"] == trial and r["feasible"]) == 0.0
    assert t.loc["fake-crash", "success_rate"] == 0


def test_old_rows_without_cpu_s_still_report(run, tmp_path):
    """Runs written before rows had cpu_s: the report loads them; the CPU column is empty."""
    old = tmp_path / "old"
    shutil.copytree(run, old)
    rows = [json.loads(x) for x in (old / "results.jsonl").read_text().splitlines()]
    (old / "results.jsonl").write_text("".join(json.dumps({k: v for k, v in r.items() if k != "cpu_s"}) + "\n"
                                               for r in rows))
    out = tmp_path / "report"
    assert report.main([str(old), "--out", str(out), "--no-figures"]) == 0
    t = pd.read_csv(out / "table_solvers.csv").set_index("solver")
    assert t["cpu_median_s"].isna().all()
    ok = [r["wall_time_s"] for r in rows if r["solver"] == "fake-line" and r["status"] == "ok"]
    assert t.loc["fake-line", "wall_median_s"] == pytest.approx(np.median(ok))
    assert "cpu_s" not in pd.read_csv(out / "results.csv").columns


def test_residual_table_matches_rows_and_paper(rep):
    out, rows = rep
    t = pd.read_csv(out / "table2_static.csv").set_index("metric")
    paper = paper_results()["static_table"]
    assert list(t.index) == [f"L{k}" for k in range(1, 10)] + ["delta", "costates_recovered"]
    assert t.loc["costates_recovered", "fake-arc_mean"] == 1.0  # the fake solvers return no co-states
    assert t.loc["costates_recovered", "paper_mean"] == 0.0
    for m in t.index[:-1]:
        assert t.loc[m, "paper_mean"] == pytest.approx(paper["mean"][m])
        assert t.loc[m, "paper_std"] == pytest.approx(paper["std"][m])
        key = "delta_paper" if m == "delta" else m
        # over the feasible ok rows only
        vals = [r[key] for r in rows if r["solver"] == "fake-arc" and r["status"] == "ok" and r["feasible"]]
        assert t.loc[m, "fake-arc_mean"] == pytest.approx(np.mean(vals), rel=1e-9, abs=1e-300)
        assert t.loc[m, "fake-arc_std"] == pytest.approx(np.std(vals), rel=1e-9, abs=1e-300)
    assert np.isnan(t.loc["L1", "fake-crash_mean"])
    tex = (out / "table2_static.tex").read_text()
    assert r"\toprule" in tex and r"\bottomrule" in tex and "Table II" in tex
    # LaTeX losses are x 1e-3 like the paper: the paper's L2 mean 0.05713 shows as 57.13
    assert re.search(r"^L2 & 57\.13 & 128\.4 ", tex, re.M)
    w = pd.read_csv(out / "table1_loss_weights.csv").set_index("field")
    assert w.loc["Static", "w_L1"] == 100 and w.loc["Time-varying", "w_L7"] == 75


def test_interior_table_covers_the_trials_whose_best_path_keeps_off_the_walls(run, tmp_path, monkeypatch):
    from mintex.run.runstore import RunStore

    store = RunStore(run)
    rows = store.rows()
    (a, b), (c, d) = store.problem().workspace
    clear = {}
    for t in sorted({r["trial"] for r in rows}):
        best = next(r for r in rows if r["trial"] == t and r["feasible"] and r["delta"] == 0.0)
        x = store.load_trajectory(t, best["solver"]).x
        clear[t] = min((x[:, 0] - a).min(), (b - x[:, 0]).min(), (x[:, 1] - c).min(), (d - x[:, 1]).min())
    cut = float(np.median(list(clear.values())))  # a clearance that some trials' best paths keep, some not
    inner = {t for t, v in clear.items() if v >= cut}
    assert 0 < len(inner) < len(clear)
    monkeypatch.setattr(tables, "WALL_CLEARANCE", cut)
    assert report.interior_trials(store, rows) == sorted(inner)
    out = tmp_path / "rep"
    assert report.main([str(run), "--out", str(out), "--no-figures"]) == 0
    t = pd.read_csv(out / "table2_static_interior.csv").set_index("metric")
    vals = [r["L1"] for r in rows if r["solver"] == "fake-arc" and r["status"] == "ok" and r["trial"] in inner]
    assert t.loc["L1", "fake-arc_mean"] == pytest.approx(np.mean(vals), rel=1e-9, abs=1e-300)
    assert "table2_static_interior.csv" in (out / "index.md").read_text()


def test_every_table_and_figure_exists_and_is_indexed(rep):
    out, rows = rep
    index = (out / "index.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", index)
    assert links and all((out / link).is_file() for link in links)
    for stem in ("table1_loss_weights", "table2_static", "table_solvers"):
        assert f"{stem}.csv" in links and f"{stem}.tex" in links
    figs = {p.stem for p in out.glob("fig_*.png")}
    assert {"fig_box_delta", "fig_box_wall", "fig_multipath", "fig_paths_trial0"} <= figs
    assert any(f.startswith("fig_panel_trial") for f in figs)
    for f in figs:
        assert (out / f"{f}.pdf").is_file() and f"{f}.png" in links


def test_break_even_and_time_varying_table():
    rows = []
    for t in range(4):
        for s, wall, build in (("pinn", 10.0, 0.5), ("pinn-pair", 0.1, 99.0), ("nn-pair", 0.1, 49.5),
                               ("reference", 1.0, 0.0)):
            rows.append({"trial": t, "solver": s, "status": "ok", "feasible": True, "wall_time_s": wall,
                         "build_time_s": build, "delta": 0.0, "delta_paper": 0.0, "terminal_miss": 0.0,
                         **{f"L{k}": float(k + t) for k in range(1, 10)}})
    tab = report.solver_table(rows, ["pinn", "pinn-pair", "nn-pair", "reference"]).set_index("solver")
    assert tab.loc["pinn-pair", "break_even_vs"] == "pinn" and tab.loc["nn-pair", "break_even_vs"] == "pinn"
    assert tab.loc["pinn-pair", "break_even_queries"] == pytest.approx(99.0 / 9.9)
    assert tab.loc["nn-pair", "break_even_queries"] == pytest.approx(49.5 / 9.9)
    assert np.isnan(tab.loc["reference", "break_even_queries"])
    res = report.residual_table(rows, ["pinn"], "time_varying").set_index("metric")
    assert np.isnan(res.loc["L2", "paper_mean"]) and res.loc["L4", "paper_mean"] == pytest.approx(0.02081)
    assert res.loc["L3", "pinn_mean"] == pytest.approx(np.mean([3.0 + t for t in range(4)]))


def test_invalid_run_folder_exits_2(tmp_path, capsys):
    assert run_main(report.main, [str(tmp_path / "nope")], prog="mintex.report") == 2
    (tmp_path / "empty").mkdir()
    assert run_main(report.main, [str(tmp_path / "empty")], prog="mintex.report") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("mintex.report: error:") for e in err)
    assert not (ROOT / "reports" / "nope").exists() and not (ROOT / "reports" / "empty").exists()


def test_index_opens_with_the_short_summary_and_captions_name_the_problem(rep):
    out, rows = rep
    index = (out / "index.md").read_text()
    head, _, rest = index.partition("## Summary")
    assert rest and "## Tables" in rest and rest.index("| solver |") < rest.index("## Tables")
    table = [ln for ln in rest.split("## Tables")[0].splitlines() if ln.startswith("|")]
    assert table[0].replace(" ", "") == "|solver|success|within0.001|CPUmedian(s)|δmedian|problem|"
    assert len(table) == 2 + len(SOLVERS)
    for s in SOLVERS:
        mine = [r for r in rows if r["solver"] == s]
        good = [r for r in mine if r["status"] == "ok" and r["feasible"]]
        close = [r for r in good if r["delta"] <= 1e-3]
        line = next(ln for ln in table if ln.startswith(f"| {s} "))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == f"{len(good)}/{len(mine)}" and cells[2] == f"{len(close)}/{len(mine)}"
        assert cells[5] == "box-constrained"  # the run's problem (the default)
    # the 30-column comparison is linked, not printed
    assert "| wall_median_s" not in index and "table_solvers.csv" in index
    captions = [ln for ln in index.splitlines() if ln.startswith("**fig_")]
    assert captions and all("(box-constrained)" in c for c in captions)


def test_log_axes_label_no_minor_ticks():
    from matplotlib.ticker import NullFormatter

    from mintex.report.figures import plt, tidy_log_axes

    fig, ax = plt.subplots()
    ax.plot([0.3, 0.9], [1e-3, 5e-3])  # less than a decade on each axis: matplotlib labels minor ticks
    ax.set_xscale("log")
    ax.set_yscale("log")
    tidy_log_axes(fig)
    fig.canvas.draw()
    for axis in (ax.xaxis, ax.yaxis):
        assert isinstance(axis.get_minor_formatter(), NullFormatter)
        labels = [t.get_text() for t in axis.get_majorticklabels() if t.get_text()]
        assert 1 <= len(labels) <= 8
    plt.close(fig)
