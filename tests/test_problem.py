"""Problem spec: JSON round trip, presets, validation messages, property-based loader tests."""

import copy
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mintex.problem.loader import loads_problem
from mintex.problem.presets import field_preset, paper_field, paper_problem, random_field
from mintex.problem.spec import Problem, ProblemError

EXAMPLE = {
    "workspace": [[-15, 15], [-15, 15]],
    "speed": 10.0,
    "lam": 0.0,
    "field": {"kind": "static", "base": 1.0, "scale": 5.0,
              "rbf": [{"a0": 0.42, "center": [-4.8, -4.5], "Lambda": [[0.094, 0.0], [0.0, 6.13]]}]},
    "start": [-10.0, -10.0],
    "goal": [10.0, 8.0],
}


def load(obj):
    return loads_problem(json.dumps(obj))


def test_example_round_trips_exactly():
    prob = load(EXAMPLE)
    assert prob.to_json() == json.loads(json.dumps(EXAMPLE))
    assert load(prob.to_json()) == prob
    assert hash(prob) == hash(load(EXAMPLE))  # frozen value


def test_base_and_scale_default_to_1_and_5():
    obj = copy.deepcopy(EXAMPLE)
    del obj["field"]["base"], obj["field"]["scale"]
    f = load(obj).field
    assert (f.base, f.scale) == (1.0, 5.0)


def test_paper_presets_match_the_shipped_field():
    raw = json.load(open("mintex/problem/data/paper_field.json"))
    f = paper_field()
    assert len(f.rbf) == 11 and f.kind == "static"
    assert f.rbf[0].Lambda[0][0] == pytest.approx(1 / raw["peaks"][0]["sigma"][0] ** 2)
    assert field_preset("paper-time-varying").kind == "time_varying"
    obj = dict(EXAMPLE, field="paper-static")
    assert load(obj).field == f
    # c at a peak centre of the static field, by hand
    peak = raw["peaks"][10]
    assert f.threat(peak["center"]) >= 1 + 5 * peak["a0"]


def test_random_field_is_seeded():
    assert random_field(3) == random_field(3)
    assert random_field(3) != random_field(4)
    assert field_preset("random-tv:3").kind == "time_varying"
    assert field_preset("random:3").rbf == field_preset("random-tv:3").rbf


BAD = [
    (lambda o: o.pop("speed"), "speed: missing key"),
    (lambda o: o.update(extra=1), "extra: unknown key"),
    (lambda o: o["field"].update(colour="red"), "field.colour: unknown key"),
    (lambda o: o.update(speed=0), "speed = 0.0: must be > 0"),
    (lambda o: o.update(speed=-3), "speed = -3.0: must be > 0"),
    (lambda o: o.update(lam=-1), "lam = -1.0: must be >= 0"),
    (lambda o: o.update(speed="fast"), "speed = \"fast\": expected a number"),
    (lambda o: o.update(start=[1.0]), "start = [1.0]: expected a list of 2 numbers"),
    (lambda o: o.update(start=[20.0, 0.0]), "start = [20.0, 0.0]: outside the workspace"),
    (lambda o: o.update(goal=[0.0, -16.0]), "goal = [0.0, -16.0]: outside the workspace"),
    (lambda o: o.update(goal=[-10.0, -10.0]), "goal = [-10.0, -10.0]: 0 m from start [-10.0, -10.0]"),
    # the degenerate pair: not farther apart than the default miss tolerance (30 m / 600), one rule for all
    (lambda o: o.update(start=[-10.0, 1.0], goal=[-10.0, 1.0000001]),
     "not farther than the workspace's longer side"),
    (lambda o: o.update(start=[-10.0, 1.0], goal=[-10.0, 1.0499]), "/ 600 = 0.05 m (the default miss tolerance)"),
    (lambda o: o["field"]["rbf"][0].update(Lambda=[[1, 0.5], [0.2, 1]]), "field.rbf[0].Lambda"),
    (lambda o: o["field"]["rbf"][0].update(Lambda=[[1, 0], [0, -1]]), "must be positive definite"),
    (lambda o: o["field"]["rbf"][0].update(a0=-5.0), "field can go negative"),
    (lambda o: o["field"].update(kind="dynamic"), "field.kind = \"dynamic\""),
    (lambda o: o.update(field="paper-wobbly"), "field = \"paper-wobbly\": unknown preset"),
    (lambda o: o.update(field="random:x"), "seed must be an integer"),
    (lambda o: o.update(workspace=[[1, -1], [0, 1]]), "workspace[0] = [1.0, -1.0]: min must be < max"),
    (lambda o: o["field"]["rbf"][0].update(center=[0.0, math.inf]), "field.rbf[0].center[1]"),
]


@pytest.mark.parametrize("mutate,message", BAD)
def test_invalid_input_names_the_key(mutate, message):
    obj = copy.deepcopy(EXAMPLE)
    mutate(obj)
    text = json.dumps(obj).replace("Infinity", "1e999")  # json has no inf literal
    with pytest.raises(ProblemError) as err:
        loads_problem(text)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_malformed_json():
    with pytest.raises(ProblemError, match="malformed JSON"):
        loads_problem('{"speed": 10,', "p.json")


def test_with_endpoints_validates():
    prob = paper_problem()
    assert prob.with_endpoints((0, 0), (1, 1)).goal == (1.0, 1.0)
    with pytest.raises(ProblemError, match="outside"):
        prob.with_endpoints((0, 0), (99, 1))


# ----------------------------------------------------------------- property-based loader tests
finite = st.floats(-14.9, 14.9, allow_nan=False)
peak = st.fixed_dictionaries({
    "a0": st.floats(0.0, 3.0), "center": st.lists(finite, min_size=2, max_size=2),
    "sx": st.floats(0.2, 5.0), "sy": st.floats(0.2, 5.0), "rho": st.floats(-0.9, 0.9)})


def make_spec(start, goal, peaks, kind, speed, lam):
    rbf = []
    for p in peaks:
        cov = np.array([[p["sx"] ** 2, p["rho"] * p["sx"] * p["sy"]],
                        [p["rho"] * p["sx"] * p["sy"], p["sy"] ** 2]])
        L = np.linalg.inv(cov)
        L = 0.5 * (L + L.T)
        rbf.append({"a0": p["a0"], "center": p["center"], "Lambda": L.tolist()})
    return {"workspace": [[-15, 15], [-15, 15]], "speed": speed, "lam": lam,
            "field": {"kind": kind, "rbf": rbf}, "start": start, "goal": goal}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(finite, min_size=2, max_size=2), st.lists(finite, min_size=2, max_size=2),
       st.lists(peak, max_size=4), st.sampled_from(["static", "time_varying"]),
       st.floats(0.1, 50), st.floats(0, 5))
def test_valid_specs_load_and_round_trip(start, goal, peaks, kind, speed, lam):
    if np.hypot(goal[0] - start[0], goal[1] - start[1]) <= 0.05:  # degenerate (side / 600): refused, see below
        goal = [start[0] + (0.5 if start[0] < 0 else -0.5), start[1]]  # stays inside the box
    spec = make_spec(start, goal, peaks, kind, speed, lam)
    prob = load(spec)
    assert load(prob.to_json()) == prob
    assert isinstance(prob, Problem)
    assert prob.field.threat(prob.start) > 0


KEYS = ["workspace", "speed", "lam", "field", "start", "goal"]
junk = st.one_of(st.none(), st.booleans(), st.text(max_size=5), st.floats(allow_nan=True),
                 st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(),
                                                                      max_size=2))


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(KEYS), junk)
def test_invalid_specs_raise_problem_error_naming_the_key(key, value):
    obj = copy.deepcopy(EXAMPLE)
    obj[key] = value
    try:
        load(obj)
    except ProblemError as exc:
        assert str(exc).startswith(key) or str(exc).startswith(f"{key}.") or key in str(exc)
        assert "\n" not in str(exc)
    # A few junk values are valid (e.g. lam = 1.0): then loading must simply succeed.


@settings(max_examples=40, deadline=None)
@given(st.text(max_size=40))
def test_arbitrary_text_never_crashes_the_loader(text):
    try:
        loads_problem(text)
    except ProblemError as exc:
        assert "\n" not in str(exc)
