"""Where solvers search: the bounded domain of a problem whose box does not constrain it, and grids on it.

Without the box constraint (the paper's formulation) a solver that needs a bounded domain (a grid, a graph
seed, a lower bound's box) uses the workspace grown on every side (:func:`solve_domain`); these helpers say
how far, how many grid nodes that takes, and when a gridded field does not cover it.
"""

from __future__ import annotations

from mintex.problem.spec import Problem

# Without the box constraint, solvers that need a bounded domain (grids, graph seeds) use the
# workspace grown by this fraction of its longer side on every side (7.5 m on the paper's 30 m box:
# the measured unconstrained optima of the paper's pairs leave the box by at most 3 m).
DOMAIN_MARGIN = 0.25


def grown(box, margin: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The box ((a, b), (c, d)) grown by ``margin`` on every side."""
    (a, b), (c, d) = box
    return ((a - margin, b + margin), (c - margin, d + margin))


def solve_domain(problem: Problem, margin: float = DOMAIN_MARGIN):
    """Where a solver that needs a bounded domain searches: the workspace itself when it constrains the
    problem, else the workspace grown by ``margin`` times its longer side on every side."""
    if problem.box_constraint:
        return problem.workspace
    (a, b), (c, d) = problem.workspace
    return grown(problem.workspace, margin * max(b - a, d - c))


def grid_margin_warning(problem: Problem) -> str | None:
    """A one-line warning when a gridded field without the box constraint does not cover the domain
    paths may use (:func:`solve_domain`): outside its rectangle the field is clamped to its edge values,
    so its gradient jumps at the edge, where collocation and the shooting solvers may not converge
    (docs/benchmark.md, "Gridded fields").  None when there is nothing to say."""
    g = problem.field.grid
    if g is None or problem.box_constraint:
        return None
    dom = solve_domain(problem)
    if all(lo <= a and hi >= b for (lo, hi), (a, b) in zip((g.x1, g.x2), dom)):
        return None
    return (f"warning: field.grid covers {list(g.x1)} x {list(g.x2)}, less than the region "
            f"{list(dom[0])} x {list(dom[1])} paths may use without the box constraint; outside the grid the "
            "field is clamped to its edge values (its gradient jumps there)")


def grid_points(n: int, workspace, box) -> int:
    """The node count on ``box`` of a grid with n nodes across ``workspace``'s longer side (the same spacing)."""
    (a, b), (c, d) = workspace
    (e, f), (g, h) = box
    return n if box == workspace else int(round((n - 1) * max(f - e, h - g) / max(b - a, d - c))) + 1
