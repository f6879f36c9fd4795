"""mintex.run.options: one way to turn option dicts into typed configs, one error format for every solver."""

from dataclasses import dataclass

import pytest

from mintex.run.options import apply_options, check_choice


@dataclass
class Cfg:
    n: int = 3
    rate: float = 0.5
    on: bool = False
    name: str = "a"
    radii: tuple = (1.0, 2.0)


def test_accepted_forms():
    cfg = apply_options(Cfg(), {"n": "7", "rate": 2, "on": "yes", "name": "b", "radii": [3, 4.5]})
    assert (cfg.n, cfg.rate, cfg.on, cfg.name, cfg.radii) == (7, 2.0, True, "b", (3.0, 4.5))
    assert apply_options(Cfg(), {"n": 4.0, "on": 0, "radii": 2}).__dict__ == \
        {"n": 4, "rate": 0.5, "on": False, "name": "a", "radii": (2.0,)}
    assert apply_options(Cfg(), {"skipme": 1}, skip=("skipme",)) == Cfg()
    assert apply_options(Cfg(), {"name": 2024}).name == "2024"  # --option curve=2024 arrives as a number
    assert apply_options(Cfg(), {"n": 2**60 + 1}).n == 2**60 + 1  # integers stay exact


@pytest.mark.parametrize("key,value,kind", [("n", 2.5, "int"), ("n", "many", "int"), ("n", True, "int"),
                                            ("rate", "fast", "float"), ("on", "maybe", "bool"),
                                            ("on", 2, "bool"), ("name", None, "str"), ("radii", ["x"], "tuple")])
def test_values_of_the_wrong_kind_are_rejected_in_one_line(key, value, kind):
    with pytest.raises(ValueError) as err:
        apply_options(Cfg(), {key: value})
    assert str(err.value) == f"option {key} = {value!r}: expected {kind}"


def test_unknown_keys_name_the_key_and_the_known_ones():
    known = r"\(known: n, rate, on, name, radii\)"
    with pytest.raises(ValueError, match=rf"^option 'm': unknown for preset x {known}$"):
        apply_options(Cfg(), {"m": 1}, context=" for preset x")
    with pytest.raises(ValueError, match=r"^option seeds = 'x': choose sweep or uniform$"):
        check_choice("seeds", "x", ("sweep", "uniform"))


@pytest.mark.parametrize("name", ["collocation", "reference", "shooting-scipy", "shooting-gekko", "pinn",
                                  "pinn-x0", "pinn-pair", "nn-x0", "nn-pair"])
def test_every_solver_reports_a_bad_option_the_same_way(name):
    from mintex.problem.presets import paper_problem
    from mintex.run import solvers

    cls = solvers.get(name)
    with pytest.raises(ValueError, match=r"^option 'no_such_option': unknown"):
        cls(paper_problem("paper-static"), None, {"no_such_option": 1})


@pytest.mark.parametrize("preset,key,value", [("fast", "n_points", 1), ("fast", "width", 0),
                                              ("fast", "refine_iters", -1), ("fast", "candidate_points", 1),
                                              ("paper", "epochs", -5), ("paper", "costate_depth", 0),
                                              ("smoke", "n_out", 0)])
def test_pinn_rejects_sizes_and_counts_out_of_range(preset, key, value):
    from mintex.neural.recipes import make_config

    with pytest.raises(ValueError, match=rf"^option {key} = {value}: must be "):
        make_config(preset, {key: value})
    make_config(preset, {key: 2})  # in range: accepted
