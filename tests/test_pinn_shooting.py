"""pinn-shooting: the straight line from the line guess, agreement with shooting-scipy from the smoke
PINN's guess (static and time-varying, both polishes), the PINN's answer when the polish fails or
costs more (never worse than ``pinn`` on the same seed), failures reported not raised, and invalid
options."""

import numpy as np
import pytest

from mintex.physics.evaluate import score
from mintex.problem.spec import RBF, Field, Problem
from mintex.run import solvers
from mintex.run.options import OptionError
from tests.known_problems import UNIFORM, WS

# One peak beside the start-goal line: one cheapest detour (the side away from the peak).
ONE_PEAK = Field("static", (RBF(1.0, (0.0, 1.5), ((0.5, 0.0), (0.0, 0.5))),), 1.0, 5.0)
STATIC = Problem(WS, 10.0, 0.0, ONE_PEAK, (-5.0, 0.0), (5.0, 0.0))
TIME_VARYING = Problem(WS, 10.0, 0.0, Field("time_varying", ONE_PEAK.rbf, 1.0, 5.0), (-5.0, 0.0), (5.0, 0.0))
INFO_KEYS = {"lm": {"nfev", "pinn_train_time_s", "guess_p0", "guess_tf", "lm_residual", "guess", "polish"},
             "bvp": {"bvp_nodes", "bvp_iterations", "bvp_max_residual", "pinn_train_time_s", "guess", "polish"}}


def solver(name, problem, preset=None, **options):
    return solvers.get(name)(problem, preset, options)


def hamiltonian(problem, traj):
    c = problem.field.threat(traj.x, traj.t) if problem.field.time_varying else problem.field.threat(traj.x)
    return problem.lam + c + problem.speed * (traj.p[:, 0] * np.cos(traj.psi) + traj.p[:, 1] * np.sin(traj.psi))


@pytest.mark.parametrize("polish", ["bvp", "lm"])
def test_line_guess_on_a_uniform_field_gives_the_straight_line_at_the_exact_cost(polish):
    out = solver("pinn-shooting", UNIFORM, "smoke", guess="line", polish=polish).run(UNIFORM)
    assert out.status == "ok", out.message
    assert INFO_KEYS[polish] <= set(out.info) and out.info["guess"] == "line" and out.info["answer"] == "polished"
    assert out.info["pinn_train_time_s"] == 0.0  # no training
    if polish == "lm":
        assert out.iterations == out.info["nfev"] <= 5
        assert out.info["lm_residual"] <= 1e-6
    else:
        assert out.iterations == out.info["bvp_iterations"] <= 5
        assert out.info["bvp_max_residual"] <= 1e-6
    exact = (UNIFORM.lam + UNIFORM.field.base) * UNIFORM.distance / UNIFORM.speed
    ev = score(UNIFORM, out)
    assert abs(ev.cost - exact) <= 1e-9 * exact and ev.feasible
    tr = out.trajectory
    assert abs(tr.tf - UNIFORM.distance / UNIFORM.speed) <= 1e-9
    d = (UNIFORM.xf - UNIFORM.x0) / UNIFORM.distance
    rel = tr.x - UNIFORM.x0
    assert np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() <= 1e-9
    assert np.abs(hamiltonian(UNIFORM, tr)).max() <= 1e-9


@pytest.fixture(scope="module")
def results():
    out = {}
    for name, prob in (("static", STATIC), ("time_varying", TIME_VARYING)):
        shooting = solver("shooting-scipy", prob).run(prob)
        for polish in ("bvp", "lm"):
            out[name, polish] = (solver("pinn-shooting", prob, "smoke", polish=polish).run(prob), shooting)
    return out


@pytest.mark.parametrize("polish", ["bvp", "lm"])
@pytest.mark.parametrize("kind", ["static", "time_varying"])
def test_smoke_pinn_guess_converges_to_shooting_scipys_extremal(results, kind, polish):
    prob = STATIC if kind == "static" else TIME_VARYING
    hybrid, shooting = results[kind, polish]
    assert hybrid.status == "ok", hybrid.message
    assert shooting.status == "ok", shooting.message
    assert INFO_KEYS[polish] <= set(hybrid.info) and hybrid.info["guess"] == "pinn"
    assert hybrid.info["answer"] == "polished", hybrid.message
    assert hybrid.info["pinn_train_time_s"] > 0 and hybrid.iterations >= 1
    assert np.isfinite(hybrid.info["pinn_cost"])
    assert hybrid.checkpoints  # the PINN's, for the work-precision figure
    ev, ref = score(prob, hybrid), score(prob, shooting)
    assert ev.feasible and ev.terminal_miss <= 1e-5
    assert abs(ev.cost - ref.cost) <= 1e-6 * ref.cost
    assert np.abs(hybrid.trajectory.x[:, 1]).max() > 0.5  # the detour, not the line over the peak
    ham = hamiltonian(prob, hybrid.trajectory)  # H(tf) = 0; on a static field H = 0 throughout
    assert np.abs(ham if kind == "static" else ham[-1:]).max() <= 1e-6


def test_lm_budget_exhausted_is_a_failed_output_with_its_record():
    out = solver("pinn-shooting", TIME_VARYING, "smoke", guess="line", polish="lm", max_nfev=1).run(TIME_VARYING)
    assert out.status == "failed" and out.trajectory is None
    assert "did not converge" in out.message
    assert out.info["nfev"] == out.iterations >= 1 and out.info["lm_residual"] > 1e-6
    assert out.info["guess_tf"] == pytest.approx(TIME_VARYING.distance / TIME_VARYING.speed)


@pytest.mark.parametrize("polish,options", [("lm", {"max_nfev": 1}), ("bvp", {"bvp_max_nodes": 101})])
def test_a_failed_polish_returns_the_pinns_own_answer_and_says_so(polish, options):
    """The polish is starved (one LM evaluation; no room for solve_bvp to refine its mesh): the PINN's
    answer comes back, as `pinn` gives it on the same seed, and the message says why; with
    fallback=false the row is a failure."""
    out = solver("pinn-shooting", TIME_VARYING, "smoke", polish=polish, **options).run(TIME_VARYING)
    assert out.status == "ok" and out.info["answer"] == "pinn", out.message
    assert out.message.startswith("the PINN's answer") and "did not converge" in out.message
    alone = solver("pinn", TIME_VARYING, "smoke").run(TIME_VARYING)
    assert np.array_equal(out.trajectory.x, alone.trajectory.x)
    off = solver("pinn-shooting", TIME_VARYING, "smoke", polish=polish, fallback=False, **options)
    off = off.run(TIME_VARYING)
    assert off.status == "failed" and off.trajectory is None and "did not converge" in off.message


def test_a_checkpoint_polishes_when_the_answers_polish_fails(monkeypatch):
    """The polish of the PINN's answer is made to fail: with polish_from=checkpoints (default) one of its
    PMP-trained checkpoints is polished into the detour instead, and the row says which; with
    polish_from=answer the PINN's own answer comes back."""
    cls = solvers.get("pinn-shooting")
    real, calls = cls._polish, []

    def first_fails(self, problem, guess, info):
        calls.append(guess)
        if len(calls) == 1:
            return None, "solve_bvp did not converge: forced", 0
        return real(self, problem, guess, info)

    monkeypatch.setattr(cls, "_polish", first_fails)
    out = solver("pinn-shooting", STATIC, "smoke").run(STATIC)
    assert out.status == "ok" and out.info["answer"] == "polished", out.message
    tried = out.info["polishes"]
    assert len(tried) == len(calls) >= 2 and tried[0][1] == "solve_bvp did not converge: forced"
    assert tried[0][0] == out.info["pinn_kept"] and out.info["polished_from"] != tried[0][0]
    assert out.info["polished_from"] in {c.label for c in out.checkpoints} - {"fit"}
    assert f"from the PINN's checkpoint '{out.info['polished_from']}'" in out.message
    shooting = score(STATIC, solver("shooting-scipy", STATIC).run(STATIC))
    assert abs(score(STATIC, out).cost - shooting.cost) <= 1e-6 * shooting.cost
    calls.clear()
    alone = solver("pinn-shooting", STATIC, "smoke", polish_from="answer").run(STATIC)
    assert len(calls) == 1 and alone.info["answer"] == "pinn" and len(alone.info["polishes"]) == 1
    assert alone.message.startswith("the PINN's answer (bvp from the pinn guess: solve_bvp did not converge: "
                                    "forced); ")  # then the wall label (mintex.run.solvers.Solver.wall_label)


def test_the_hybrid_is_never_worse_than_its_pinn_on_the_same_seed(results):
    for kind, prob in (("static", STATIC), ("time_varying", TIME_VARYING)):
        alone = score(prob, solver("pinn", prob, "smoke").run(prob))
        for polish in ("bvp", "lm"):
            ev = score(prob, results[kind, polish][0])
            assert ev.feasible or not alone.feasible
            if alone.feasible:
                assert ev.credited_cost <= alone.credited_cost * (1 + 1e-12), (kind, polish)


@pytest.mark.parametrize("options,match", [
    ({"no_such_option": 1}, "unknown"),
    ({"guess": "eikonal"}, "guess"),
    ({"polish": "newton"}, "polish"),
    ({"polish_from": "final"}, "polish_from"),
    ({"bvp_tol": 0.0}, "bvp_tol"),
    ({"bvp_nodes": 2}, "bvp_nodes"),
    ({"max_nfev": 0}, "max_nfev"),
    ({"tol": 0.0}, "tol"),
    ({"pinn_width": 0}, "pinn_width = 0: must be >= 1"),
    ({"pinn_widht": 8}, "pinn_widht"),
])
def test_invalid_option_raises_option_error(options, match):
    cls = solvers.get("pinn-shooting")
    with pytest.raises(OptionError, match=match):
        cls.check_options("smoke", options)
    with pytest.raises(OptionError, match=match):
        cls(STATIC, "smoke", options)


def test_pinn_options_pass_through_with_the_prefix():
    s = solver("pinn-shooting", STATIC, "smoke", pinn_width=8, max_nfev=7)
    assert s.pinn_cfg.width == 8 and s.cfg.max_nfev == 7
    cfg = s.config()
    assert cfg["preset"] == "smoke" and cfg["pinn_width"] == 8 and cfg["guess"] == "pinn"
