"""Malformed input: each bad problem file is refused by the loader and the CLIs in one line, exit 2.

Also: a hypothesis fuzz of the loader (arbitrary JSON values and bytes raise ProblemError or nothing;
valid problems load and give a row), the stated limits, and no import cycles inside ``mintex``."""

import ast
import copy
import json
import math
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mintex import compare, solve
from mintex import train as train_cli
from mintex.physics.evaluate import score
from mintex.problem import loader
from mintex.problem.loader import MAX_FILE_BYTES, load_field_spec, load_problem, loads_problem, problem_from_json
from mintex.problem.spec import MAX_MAGNITUDE, MAX_PEAKS, Problem, ProblemError
from mintex.problem.trajectory import SolverOutput, Trajectory
from mintex.run import solvers
from mintex.run.cli import run_main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = {
    "workspace": [[-15, 15], [-15, 15]], "speed": 10.0, "lam": 0.0,
    "field": {"kind": "static", "base": 1.0, "scale": 5.0,
              "rbf": [{"a0": 0.42, "center": [-4.8, -4.5], "Lambda": [[0.094, 0.0], [0.0, 6.13]]}]},
    "start": [-10.0, -10.0], "goal": [10.0, 8.0],
}
EXAMPLE_TEXT = json.dumps(EXAMPLE)


def _peaks(n: int) -> bytes:
    obj = copy.deepcopy(EXAMPLE)
    obj["field"]["rbf"] = obj["field"]["rbf"] * n
    return json.dumps(obj).encode()


# name -> (file content, or None for a directory; a fragment the one-line message must hold)
MALFORMED = {
    "binary": (b"\xff\xfe{", "not UTF-8 text (byte 0xff at offset 0)"),
    "directory": (None, "cannot read (Is a directory)"),
    "empty": (b"", "empty"),
    "whitespace": (b" \n\t", "empty"),
    "array": (b"[1, 2]", "not an array"),
    "number": (b"3", "not a number"),
    "string": (b'"paper-static"', "not a string"),
    "null": (b"null", "not null"),
    "malformed": (b'{"speed": 10,', "malformed JSON"),
    "deeply-nested": (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    "1e308": (EXAMPLE_TEXT.replace('"speed": 10.0', '"speed": 1e308').encode(),
              f"speed = 1e+308: magnitude must be <= {MAX_MAGNITUDE:g}"),
    "1e999": (EXAMPLE_TEXT.replace('"a0": 0.42', '"a0": 1e999').encode(), "field.rbf[0].a0 = inf: must be finite"),
    "Infinity": (EXAMPLE_TEXT.replace('"lam": 0.0', '"lam": Infinity').encode(), "lam = inf: must be finite"),
    "NaN": (EXAMPLE_TEXT.replace('"goal": [10.0', '"goal": [NaN').encode(), "goal[0] = nan: must be finite"),
    "huge-int": (EXAMPLE_TEXT.replace('"speed": 10.0', '"speed": 1' + "0" * 400).encode(),
                 "speed = ~1e+400: magnitude must be"),
    "huge-int-5000-digits": (EXAMPLE_TEXT.replace('"speed": 10.0', '"speed": -1' + "0" * 5000).encode(),
                             "speed = -~1e+5000: magnitude must be"),
    "overflowing-threat": (EXAMPLE_TEXT.replace('"scale": 5.0', '"scale": 1e99').replace('"a0": 0.42', '"a0": 1e9')
                           .encode(), "field: the threat"),
    "overflowing-crossing-time": (EXAMPLE_TEXT.replace('"speed": 10.0', '"speed": 1e-99').encode(),
                                  "speed = 1e-99: the time to cross the workspace"),
    "box-constraint-string": (EXAMPLE_TEXT.replace('"lam": 0.0', '"lam": 0.0, "box_constraint": "no"').encode(),
                              'box_constraint = "no": expected true or false'),
    "box-constraint-number": (EXAMPLE_TEXT.replace('"lam": 0.0', '"lam": 0.0, "box_constraint": 0').encode(),
                              "box_constraint = 0: expected true or false"),
    "thousands-of-peaks": (_peaks(3000), f"field.rbf: 3000 peaks; at most {MAX_PEAKS} are supported"),
    "over-1-MiB": (EXAMPLE_TEXT.encode() + b" " * MAX_FILE_BYTES, f"larger than {MAX_FILE_BYTES // 1024} KiB"),
}


def make(tmp_path: Path, kind: str) -> Path:
    content, _ = MALFORMED[kind]
    path = tmp_path / f"{kind}.json"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    return path


@pytest.mark.parametrize("kind", MALFORMED)
def test_loader_refuses_each_malformed_file_in_one_line_naming_it(tmp_path, kind):
    path = make(tmp_path, kind)
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and MALFORMED[kind][1] in msg and "\n" not in msg, msg
    with pytest.raises(ProblemError, match=f"^--field {path}: "):
        load_field_spec(str(path))


def _cli_argv(cli: str, path: Path, out: Path) -> list[str]:
    """Arguments under which only the problem file can be wrong; every output goes under ``out``."""
    if cli == "solve":
        return [str(path), "--solver", "collocation", "--trajectory", str(out / "t.csv"),
                "--plot", str(out / "t.png")]
    if cli == "compare":
        return ["--field", str(path), "--trials", "1", "--solvers", "collocation", "--out", str(out),
                "--no-progress"]
    return ["--solver", "nn-x0", "--preset", "smoke", "--field", str(path), "--out", str(out / "m.pt"), "--quiet"]


MAINS = {"solve": solve.main, "compare": compare.main, "train": train_cli.main}


@pytest.mark.parametrize("kind", MALFORMED)
@pytest.mark.parametrize("cli", MAINS)
def test_cli_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, cli, kind):
    path = make(tmp_path, kind)
    out = tmp_path / "out"
    assert run_main(MAINS[cli], _cli_argv(cli, path, out), prog=f"mintex.{cli}") == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.startswith(f"mintex.{cli}: error: ") and err.count("\n") == 1, err
    assert str(path) in err and MALFORMED[kind][1] in err, err
    assert captured.out == "" and not out.exists()


@pytest.mark.parametrize("cli", MAINS)
def test_cli_refuses_an_unreadable_file(tmp_path, capsys, monkeypatch, cli):
    """A file the user may not read. As root, chmod 000 does not stop reads, so the open is made to fail
    as it does for other users (PermissionError) and the chmod case runs only when it bites."""
    path = tmp_path / "locked.json"
    path.write_text(EXAMPLE_TEXT)
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):  # root: simulate what open() raises for everyone else
            def denied(file, *args, **kwargs):
                raise PermissionError(13, "Permission denied", str(file))

            monkeypatch.setattr(loader, "open", denied, raising=False)
        out = tmp_path / "out"
        assert run_main(MAINS[cli], _cli_argv(cli, path, out), prog=f"mintex.{cli}") == 2
        err = capsys.readouterr().err
        assert f"{path}: cannot read (Permission denied)" in err and err.count("\n") == 1, err
        assert not out.exists()
    finally:
        path.chmod(0o600)


@pytest.mark.parametrize("cli", ["solve", "compare", "train"])
def test_cli_subprocess_non_utf8_file(tmp_path, cli):
    """The issue's case end to end (bytes ff fe 7b): exit 2, one stderr line, no traceback, nothing written."""
    path = make(tmp_path, "binary")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", f"mintex.{cli}", *_cli_argv(cli, path, out)], capture_output=True,
                       text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr == f"mintex.{cli}: error: {'--field ' if cli != 'solve' else ''}{path}: not UTF-8 text " \
                       "(byte 0xff at offset 0)\n"
    assert r.stdout == "" and not out.exists()


def test_a_preset_name_in_a_problem_is_resolved_by_the_loader_only():
    from mintex.problem.presets import paper_field

    assert loads_problem(json.dumps(dict(EXAMPLE, field="paper-static"))).field == paper_field()
    with pytest.raises(ProblemError, match='^field = "paper-static": expected a JSON object'):
        Problem.from_json(dict(EXAMPLE, field="paper-static"))  # the data model knows one form


def test_the_most_peaks_allowed_load():
    prob = loads_problem(_peaks(MAX_PEAKS))
    assert len(prob.field.rbf) == MAX_PEAKS
    with pytest.raises(ProblemError, match=f"{MAX_PEAKS + 1} peaks"):
        loads_problem(_peaks(MAX_PEAKS + 1))


def test_time_varying_rate_overflow_is_refused_with_the_field_path():
    obj = copy.deepcopy(EXAMPLE)
    obj["field"].update(kind="time_varying", scale=1e10)
    obj["field"]["rbf"][0]["a0"] = 1e50
    with pytest.raises(ProblemError, match=r"^field: the threat rate dc/dt reaches 1.25e\+110, above the limit"):
        problem_from_json(obj)


# ----------------------------------------------------------------- fuzz: arbitrary input
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


def _one_line_problem_error(fn, *args):
    try:
        return fn(*args)
    except ProblemError as exc:
        assert str(exc) and "\n" not in str(exc), repr(str(exc))
        return None


@settings(max_examples=150, deadline=None)
@given(json_values)
def test_arbitrary_json_values_raise_only_problem_error(value):
    _one_line_problem_error(problem_from_json, value, "f.json")
    _one_line_problem_error(loads_problem, json.dumps(value), "f.json")


def _leaf_paths(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaf_paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaf_paths(v, (*path, i))


PATHS = list(_leaf_paths(EXAMPLE))[1:]


@settings(max_examples=250, deadline=None)
@given(st.sampled_from(PATHS), json_values | st.sampled_from([1e308, -1e308, 10**400, 5e-324, "paper-static",
                                                               "random:3", "random:-1", [], {}]))
def test_an_arbitrary_value_anywhere_in_a_problem_raises_only_problem_error(path, value):
    obj = copy.deepcopy(EXAMPLE)
    node = obj
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    prob = _one_line_problem_error(problem_from_json, obj)
    if prob is not None:  # some values are valid (lam = 3, field = "random:3"): then it loads
        assert problem_from_json(prob.to_json()) == prob


@settings(max_examples=100, deadline=None)
@given(st.sampled_from([(), ("field",), ("field", "rbf", 0)]), st.text(max_size=80), json_values)
def test_an_unknown_key_of_any_text_is_refused_in_one_line(where, key, value):
    obj = copy.deepcopy(EXAMPLE)
    node = obj
    for k in where:
        node = node[k]
    if key in node:
        return
    node[key] = value
    with pytest.raises(ProblemError, match="unknown key$") as err:
        problem_from_json(obj, "f.json")
    assert "\n" not in str(err.value) and len(str(err.value)) < 120


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=64) | st.builds(lambda b, n: EXAMPLE_TEXT.encode()[:n] + b, st.binary(max_size=8),
                                          st.integers(0, len(EXAMPLE_TEXT))))
def test_arbitrary_bytes_raise_only_problem_error(data):
    _one_line_problem_error(loads_problem, data, "f.json")


def test_arbitrary_bytes_from_a_file(tmp_path):
    path = tmp_path / "f.json"
    rng = np.random.default_rng(0)
    for n in (1, 3, 17, 200, 5000):
        path.write_bytes(rng.bytes(n))
        with pytest.raises(ProblemError, match=f"^{path}: "):
            load_problem(path)


# ----------------------------------------------------------------- fuzz: valid problems give a row
@st.composite
def valid_specs(draw):
    """Problems at length scales 1e-3 .. 1e3 with 0-5 peaks, or a preset field on the paper's workspace."""
    if draw(st.booleans()) and draw(st.booleans()):
        spec = copy.deepcopy(EXAMPLE)
        spec["field"] = draw(st.sampled_from(["paper-static", "paper-time-varying"])
                             | st.builds("random:{}".format, st.integers(0, 10**6))
                             | st.builds("random-tv:{}".format, st.integers(0, 10**6)))
        return spec
    size = 10.0 ** draw(st.floats(-3, 3))
    x0, y0 = (size * draw(st.floats(-5, 5)) for _ in range(2))
    w, h = (size * draw(st.floats(0.2, 1.0)) for _ in range(2))
    unit = st.floats(0, 1)
    peaks = []
    for _ in range(draw(st.integers(0, 5))):
        a, c = (1 / (size * draw(st.floats(0.02, 1))) ** 2 for _ in range(2))
        b = draw(st.floats(-0.9, 0.9)) * math.sqrt(a * c)
        peaks.append({"a0": draw(st.floats(0, 3)), "center": [x0 + w * draw(unit), y0 + h * draw(unit)],
                      "Lambda": [[a, b], [b, c]]})
    start = [x0 + w * draw(st.floats(0, 0.3)), y0 + h * draw(unit)]
    goal = [x0 + w * draw(st.floats(0.7, 1)), y0 + h * draw(unit)]
    return {"workspace": [[x0, x0 + w], [y0, y0 + h]], "speed": 10.0 ** draw(st.floats(-2, 3)),
            "lam": draw(st.floats(0, 5)),
            "field": {"kind": draw(st.sampled_from(["static", "time_varying"])), "base": draw(st.floats(0.1, 5)),
                      "scale": draw(st.floats(0, 10)), "rbf": peaks},
            "start": start, "goal": goal}


def straight_line(problem: Problem) -> SolverOutput:
    t = np.linspace(0.0, problem.distance / problem.speed, 51)
    x = problem.x0 + np.outer(t / t[-1], problem.xf - problem.x0)
    d = problem.xf - problem.x0
    return SolverOutput("ok", "straight line", Trajectory(t, x, np.full(t.size, math.atan2(d[1], d[0]))))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_specs())
def test_valid_problems_load_and_give_a_row(spec):
    prob = loads_problem(json.dumps(spec), "p.json")
    assert problem_from_json(prob.to_json()) == prob
    out = straight_line(prob)
    ev = score(prob, out)
    row = solve.result_record("straight-line", "default", out, ev, 0.0, 0.0)
    json.dumps(row, allow_nan=False)
    assert row["status"] == "ok" and row["feasible"], row
    lowest = (prob.lam + prob.field.lower_bound()) * prob.distance / prob.speed
    assert lowest * (1 - 1e-6) <= row["cost"] < math.inf


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_specs())
def test_valid_problems_give_a_row_from_a_real_solver(spec):
    prob = loads_problem(json.dumps(spec), "p.json")
    cls = solvers.get("collocation")
    out, build, wall = solve.run_solver(cls, prob, None, {})
    row = solve.result_record(cls.name, cls.presets[0], out, score(prob, out), build, wall)
    json.dumps(row, allow_nan=False)
    assert row["status"] in ("ok", "failed", "timeout") and row["solver"] == "collocation"


# ----------------------------------------------------------------- import structure
def _mintex_imports(typing: bool = True) -> dict[str, set[str]]:
    """Module -> the modules of mintex and baselines it imports, at module level, inside functions and (with
    ``typing``) under TYPE_CHECKING."""
    names = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
             for pkg in ("mintex", "baselines") for p in (ROOT / pkg).rglob("*.py")}
    graph = defaultdict(set)
    for name, path in names.items():
        tree = ast.parse(path.read_text())
        typing_only = {id(n) for guard in ast.walk(tree)
                       if isinstance(guard, ast.If) and "TYPE_CHECKING" in ast.unparse(guard.test)
                       for stmt in guard.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if id(node) in typing_only and not typing:
                continue
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            else:
                continue
            graph[name] |= {t for t in targets if t in names and t not in (name, "mintex", "baselines")}
    return graph


def test_no_import_cycles_inside_mintex():
    graph = _mintex_imports()
    assert "mintex.problem.threat" in graph["mintex.problem.spec"]
    assert "mintex.problem.spec" in graph["mintex.problem.presets"]
    state: dict[str, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in sorted(graph[node]):
            assert state.get(nxt) != 1, "import cycle: " + " -> ".join([*trail, node, nxt])
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


def test_the_import_cycle_check_sees_type_level_imports(tmp_path):
    # the old circles were under TYPE_CHECKING: the check must see them
    graph = _mintex_imports(typing=True)
    assert "mintex.methods.shooting.options" in graph["mintex.methods.shooting.static"]
    assert "mintex.methods.shooting.options" not in _mintex_imports(typing=False)["mintex.methods.shooting.static"]


def _reachable(graph, start):
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


def test_solvers_do_not_import_each_other():
    from mintex.run import solvers

    modules = {e.module for e in solvers.entries()}
    assert {"baselines.collocation", "mintex.neural.ponn", "mintex.neural.pinn_shooting"} <= modules
    graph = _mintex_imports()
    for mod in sorted(modules):
        others = _reachable(graph, mod) & (modules - {mod})
        assert not others, f"{mod} imports the solver module(s) {sorted(others)}"


def test_packages_are_layered():
    """problem imports nothing else of mintex; physics only problem; the solvers never the runner's commands
    or the report."""
    graph = _mintex_imports()
    allowed = {"mintex.problem": ("mintex.problem",), "mintex.physics": ("mintex.problem", "mintex.physics"),
               "mintex.methods": ("mintex.problem", "mintex.physics", "mintex.methods", "mintex.run.options")}
    for mod, targets in graph.items():
        for pkg, ok in allowed.items():
            if mod == pkg or mod.startswith(pkg + "."):
                bad = [t for t in targets if not t.startswith(ok)]
                assert not bad, f"{mod} imports {bad}"
    for mod in ("baselines.collocation", "mintex.neural.ponn", "mintex.neural.pinn_shooting"):
        above = ("mintex.report", "mintex.compare", "mintex.solve")
        bad = [t for t in _reachable(graph, mod) if t.startswith(above)]
        assert not bad, f"{mod} reaches {bad}"
