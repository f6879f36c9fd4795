"""benchmarks/paper_readings.py (the screen of the paper recipe's readings) and the options it varies
(mintex/neural/pinn/paper.py, losses.Annealer)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch  # noqa: E402 - a declared dependency: missing fails, never skips

from benchmarks import paper_readings as pr  # noqa: E402
from mintex.neural.pinn.losses import Annealer  # noqa: E402
from mintex.neural.pinn.paper import PaperModel, annealed_terms, paper_terms, reference_term  # noqa: E402
from mintex.neural.recipes import make_config, train  # noqa: E402
from mintex.problem.presets import paper_problem  # noqa: E402
from mintex.run import solvers  # noqa: E402
from mintex.run.options import OptionError  # noqa: E402
from mintex.run.variants import parse_solver_options  # noqa: E402

PINN = solvers.get("pinn")


def config_of(options):
    return dataclasses.asdict(PINN.check_options("paper", options))


def test_design_is_a_valid_resolution_three_fraction_with_the_base_first():
    signs = np.array([[row[f] for f in pr.FACTORS] for row in pr.DESIGN])
    assert signs.shape == (8, 7) and set(signs.ravel()) == {-1, 1}
    assert (signs.sum(0) == 0).all()  # balanced
    assert (signs.T @ signs == 8 * np.eye(7)).all()  # orthogonal main effects
    assert len({tuple(r) for r in signs}) == 8
    reads = pr.readings()
    assert reads["r1"]["levels"] == {f: v[2] for f, v in pr.FACTORS.items()}  # r1 = the base levels
    preset = pr.preset_reading()
    assert preset == "r7" and set(reads[preset]["options"]) <= set(pr.FIXED)  # the levels --preset paper has
    pinned, now = config_of(reads[preset]["options"]), config_of({})  # r7 as screened, the preset
    assert {k: pinned[k] for k in pr.FIXED} == pr.FIXED  # the second screen's choices at their old values
    assert all(pinned[v[1]] == now[v[1]] for v in pr.FACTORS.values())


def test_readings_keep_their_levels_when_the_preset_takes_another_one(monkeypatch):
    before = pr.readings()
    other = "r3" if pr.preset_reading() != "r3" else "r7"
    values = {pr.FACTORS[f][1]: v for f, v in before[other]["levels"].items()}
    monkeypatch.setattr(pr, "preset_defaults", lambda: values)  # as if PaperConfig's defaults were other's
    after = pr.readings()
    assert pr.preset_reading() == other and after[other]["options"] == {}
    for name, r in after.items():
        assert r["levels"] == before[name]["levels"]
        assert {**values, **r["options"]} == {pr.FACTORS[f][1]: v for f, v in r["levels"].items()}, name
    base = {pr.FACTORS[f][1]: v[2] for f, v in pr.FACTORS.items()}
    assert after["r1"]["options"] == {k: v for k, v in base.items() if values[k] != v} != {}


def test_run_skips_finished_folders_only(tmp_path, capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(pr.subprocess, "run", lambda cmd: calls.append(cmd) or SimpleNamespace(returncode=0))
    rows = [_row(t, s) for t in range(2) for s in ("pinn:paper", "reference")]

    def folder(name, rows, levels_of=None, epochs=10_000):
        path = tmp_path / "paper-static" / name
        path.mkdir(parents=True)
        (path / "config.json").write_text(json.dumps({"trials": 2}))
        resolved = {**config_of(pr.readings()[levels_of or name]["options"]), "epochs": epochs}
        (path / "solvers.json").write_text(json.dumps({"pinn:paper": {"resolved_config": resolved}}))
        (path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return path

    folder("r3", rows)
    half = folder("r4", rows[:3])
    other = folder("r6", rows, levels_of="r7")  # finished, but as another reading
    short = folder("r8", rows, epochs=50)  # finished, but a quick check
    base = ["run", "--trials", "2", "--fields", "paper-static", "--out", str(tmp_path)]
    assert pr.main([*base, "--only", "r3,r4,r5,r6,r8"]) == 0
    out = capsys.readouterr().out
    assert "r3 on paper-static: finished, skipped" in out
    assert [c[c.index("--out") + 1] for c in calls] == [str(half), str(tmp_path / "paper-static" / "r5"),
                                                          str(other), str(short)]
    calls.clear()
    assert pr.main([*base[:2], "3", *base[3:], "--only", "r3"]) == 0  # more trials asked: runs on
    assert len(calls) == 1
    calls.clear()
    assert pr.main([*base, "--only", "r8", "--epochs", "50"]) == 0  # the quick check asked again: done
    assert calls == []


def test_every_reading_is_valid_distinct_and_given_to_compare_as_built():
    reads = pr.readings()
    configs = {}
    args = SimpleNamespace(trials=5, workers=2, timeout=3600.0, out="runs/readings", epochs=0)
    for name, r in reads.items():
        configs[name] = config_of(r["options"])
        for f, (_, key, *_levels) in pr.FACTORS.items():
            assert configs[name][key] == r["levels"][f], (name, f)
        for field in r["fields"]:
            cmd = pr.command(name, field, args)
            assert cmd[cmd.index("--box-constraint") + 1] == "false" and "--resume" in cmd
            items = [cmd[i + 1] for i, c in enumerate(cmd) if c == "--option"]
            opts = parse_solver_options(items, ["pinn:paper", "reference"])["pinn:paper"]
            assert config_of(opts) == configs[name], name  # the --option text round-trips
    for a, b in itertools.combinations(reads, 2):
        assert configs[a] != configs[b], (a, b)


def _row(trial, solver, **kw):
    row = {"trial": trial, "solver": solver, "repeat": 0, "status": "ok", "feasible": solver == "reference",
           "cpu_s": 100.0, "delta_paper": 0.5 if solver != "reference" else 0.0}
    row.update({k: 1e-3 * (trial + 1) for k in pr.TERMS})
    row.update(kw)
    return row


def test_summary_reads_a_partial_screen(tmp_path, capsys):
    done = tmp_path / "paper-static" / "r1"
    done.mkdir(parents=True)
    (done / "config.json").write_text(json.dumps({"trials": 5}))
    rows = [_row(0, "pinn:paper"), _row(0, "reference"), _row(1, "pinn:paper", status="failed", L3=None),
            _row(1, "reference")]
    (done / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"cut')
    started = tmp_path / "paper-time-varying" / "r2"
    started.mkdir(parents=True)
    (started / "config.json").write_text(json.dumps({"trials": 5}))
    assert pr.main(["summary", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "summary.md").read_text().strip() == text.strip()
    static, tv = text.split("### paper-static")[1].split("### paper-time-varying")
    line = next(s for s in static.splitlines() if s.startswith("| r1 |"))
    assert "| 2/5 |" in line and "| 0/2 |" in line and "0.001 ± 0" in line and "◀ closest" in line
    assert "| 100 |" in line  # CPU s per solve
    closeness = float(line.split("|")[-3].split()[0])
    assert closeness == pytest.approx(np.mean([abs(math.log10(1e-3 / pr.paper_table("paper-static")[k][0]))
                                               for k in pr.TERMS]), abs=0.01)
    assert sum("| pending |" in s for s in text.splitlines()) == 2 * len(pr.readings()) - 1 - 2
    assert "| 0/5 |" in next(s for s in tv.splitlines() if s.startswith("| r2 |"))


def test_archive_keeps_rows_and_metadata_only_and_summarizes_the_same(tmp_path, capsys):
    src = tmp_path / "runs" / "paper-static" / "r3"
    (src / "trajectories" / "trial_0000").mkdir(parents=True)
    (src / "trajectories" / "trial_0000" / "pinn@paper.npz").write_bytes(b"npz")
    for name in pr.ARCHIVED:
        (src / name).write_text(json.dumps({"trials": 5}) if name == "config.json" else "{}")
    (src / "results.jsonl").write_text(json.dumps(_row(0, "pinn:paper")) + "\n")
    (src / "checkpoints.jsonl").write_text("{}\n")
    (src / "pending.jsonl").write_text("{}\n")
    assert pr.main(["summary", "--out", str(tmp_path / "runs")]) == 0
    before = capsys.readouterr().out
    assert pr.main(["archive", "--out", str(tmp_path / "runs"), "--to", str(tmp_path / "kept")]) == 0
    after = capsys.readouterr().out
    kept = tmp_path / "kept" / "paper-static" / "r3"
    assert sorted(p.name for p in kept.iterdir()) == sorted(pr.ARCHIVED)
    assert (kept / "results.jsonl").read_text() == (src / "results.jsonl").read_text()
    assert after.splitlines()[0].startswith("paper_readings: archived 1 run folders")
    assert after.split("\n", 1)[1].strip() == before.strip()
    assert (tmp_path / "kept" / "summary.md").exists()


def test_new_paper_options_are_checked():
    assert annealed_terms("all") is None and annealed_terms("L8,L9") == ["L8", "L9"]
    assert annealed_terms("L1-L9") == [f"L{k}" for k in range(1, 10)]
    for bad in ({"anneal_terms": "L0"}, {"anneal_terms": "L9-L1"}, {"anneal_mode": "add"}, {"tf": "free"},
                {"anneal_cap": -1}, {"tol": -1e-3}, {"anneal_ref": "L10"}):
        with pytest.raises(OptionError):
            make_config("paper", bad)
    assert reference_term("heaviest", {f"L{k}": w for k, w in enumerate([100, 0, 2, 2, 200, 200, 75, 50, 50], 1)
                                       }) == "L5"


def test_multiply_mode_and_cap_of_the_annealer():
    a = torch.nn.Parameter(torch.tensor(0.5, dtype=torch.float64))
    b = torch.nn.Parameter(torch.tensor(2.0, dtype=torch.float64))
    y = a * torch.tanh(b * torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64))
    terms = {"L1": (y ** 2).mean(), "L3": ((y - 1) ** 2).mean(), "L8": y[0] ** 2 + a ** 2}
    w0 = {"L1": 100.0, "L3": 2.0, "L8": 50.0}

    def grads(t):
        return torch.cat([g.abs().reshape(-1) for g in torch.autograd.grad(t, [a, b], retain_graph=True)])

    hat3 = float(grads(terms["L1"]).max() / grads(terms["L3"]).mean())  # unweighted numerator
    out = Annealer(w0, mode="multiply").update(terms, [a, b])
    assert out["L3"] == pytest.approx(2.0 * (0.9 + 0.1 * hat3), rel=1e-12) and out["L1"] == 100.0
    capped = Annealer(w0, mode="multiply", cap=1.01).update(terms, [a, b])
    assert capped["L3"] == pytest.approx(2.0 * min(1.01, 0.9 + 0.1 * hat3), rel=1e-12)
    rep = Annealer(w0, cap=1.5).update(terms, [a, b])  # replace mode: weight <= cap x Table I
    assert all(rep[k] <= 1.5 * w0[k] for k in w0)


@pytest.mark.parametrize("tf", ["head", "scalar", "output"])
def test_tf_readings_train_and_their_tangents_equal_autograd(tf):
    prob = paper_problem("paper-time-varying", (-10.0, -10.0), (10.0, 8.0))
    cfg = make_config("paper", {"tf": tf, "dtype": "float64", "state_width": 16, "costate_width": 16})
    torch.manual_seed(2)
    model = PaperModel(prob, cfg).double()
    tau = torch.linspace(0, 1, 17, dtype=torch.float64)[:, None]
    fwd, out = paper_terms(prob, model, tau, "tangent")
    ref, out_ref = paper_terms(prob, model, tau.clone().requires_grad_(True), "autograd")
    assert float(out[5].detach()) == pytest.approx(float(out_ref[5].detach()), rel=1e-12)
    for k in fwd:
        assert float(fwd[k].detach()) == pytest.approx(float(ref[k].detach()), rel=1e-9, abs=1e-12), k
    res = train(prob, "paper", make_config("paper", {"tf": tf, "epochs": 2, "n_points": 32}))
    assert res.epochs == 2 and np.isfinite(res.x).all() and res.t[-1] > 0


def test_summary_ranks_the_readings_finished_on_both_fields(tmp_path, capsys):
    def store(field, name, scale, trials=1):
        d = tmp_path / field / name
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"trials": trials}))
        rows = [_row(0, "pinn:paper", **{k: scale * pr.paper_table(field)[k][0] for k in pr.TERMS
                                         if pr.paper_table(field)[k]}), _row(0, "reference")]
        (d / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))

    store("paper-static", "r1", 100.0)  # 2 decades off on both fields
    store("paper-time-varying", "r1", 100.0)
    store("paper-static", "r2", 5.0)  # within 10x on both: the closest
    store("paper-time-varying", "r2", 5.0)
    store("paper-static", "r3", 1.0)  # exact, but on one field only
    store("paper-time-varying", "r3", 1.0, trials=5)  # unfinished there
    assert pr.main(["summary", "--out", str(tmp_path)]) == 0
    both = capsys.readouterr().out.split("### Both fields")[1]
    lines = {s.split("|")[1].strip(): s for s in both.splitlines() if s.startswith("| r") and "reading" not in s}
    assert set(lines) == {"r1", "r2"}
    assert "2.00" in lines["r1"] and "| no |" in lines["r1"]
    assert "◀ closest" in lines["r2"] and "| yes |" in lines["r2"] and f"{math.log10(5):.2f}" in lines["r2"]
    assert "Closest over both fields: r2 (not finished on both fields: r3," in both


def test_a_folder_begun_under_other_preset_defaults_is_not_resumed(tmp_path, capsys, monkeypatch):
    """Its stored options meant another configuration under the old defaults: compare --resume would
    train the new meaning into it.  run says so and goes on."""
    calls = []
    monkeypatch.setattr(pr.subprocess, "run", lambda cmd: calls.append(cmd) or SimpleNamespace(returncode=0))
    other = "r7" if pr.preset_reading() != "r7" else "r3"
    begun = {k: v for k, v in pr.readings()["r2"]["options"].items()}
    folder = tmp_path / "paper-static" / "r2"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"trials": 5, "options": {"pinn:paper": begun}}))
    values = {pr.FACTORS[f][1]: v for f, v in pr.readings()[other]["levels"].items()}
    monkeypatch.setattr(pr, "preset_defaults", lambda: values)
    assert pr.main(["run", "--fields", "paper-static", "--out", str(tmp_path), "--only", "r2,r3"]) == 0
    assert "r2 on paper-static: begun under other preset defaults" in capsys.readouterr().out
    assert [c[c.index("--out") + 1] for c in calls] == [str(tmp_path / "paper-static" / "r3")]
    monkeypatch.undo()
    calls.clear()
    monkeypatch.setattr(pr.subprocess, "run", lambda cmd: calls.append(cmd) or SimpleNamespace(returncode=0))
    assert pr.main(["run", "--fields", "paper-static", "--out", str(tmp_path), "--only", "r2"]) == 0
    assert len(calls) == 1  # under the defaults it was begun with: resumed


def test_readings_pin_the_second_screens_choices_where_the_preset_moved_them(monkeypatch):
    """When pinn --preset paper takes a reading of the published pair's screen (tf_start, out_scale, ...), the
    first screen's readings still run as they were measured: those options are given at their old values."""
    values = {**pr.preset_defaults(), "tf_start": 1.25, "out_scale": "metres", "p_scale": 1.0}
    monkeypatch.setattr(pr, "preset_defaults", lambda: values)
    for name, r in pr.readings().items():
        assert r["options"]["tf_start"] == 0.0 and r["options"]["out_scale"] == "workspace", name
        assert "p_scale" not in r["options"]  # a default at the screened value is not repeated
