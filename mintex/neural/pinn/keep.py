"""The answer a per-pair network keeps: its cheapest feasible checkpoint, judged by the evaluator.

    answer, info = keep_best(problem, final, checkpoints)       # info: kept, feasible, replays

Every candidate answer (the checkpoints of a training and its final state) is replayed with the
evaluator's own integration (:func:`mintex.physics.evaluate.replay_check`: the heading flown through the true
kinematics, the default tolerance, the box where it constrains); the cheapest feasible one by credited
cost is the answer.  ``pinn --preset fast`` uses it (its ``keep_best`` and ``refine_fallbacks``
options, docs/pinn.md).
"""

from __future__ import annotations

from mintex.physics.evaluate import replay_check
from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

UNTRAINED = ("fit",)  # checkpoint labels of nets not yet trained by the PMP loss (mintex.neural.pinn.fast)
TIE = 1e-6  # relative: within it of a later answer's cost an earlier one is no cheaper (the later one has
#   trained longer, so its PMP residuals are smaller; the evaluator's cost is accurate to about this)


def trained(checkpoints) -> list:
    """The checkpoints made after the PMP loss trained the net (``UNTRAINED`` left out), in their order:
    the network's own answers, the ones :func:`keep_best` and ``pinn-shooting`` choose among."""
    return [c for c in checkpoints if c.label not in UNTRAINED]


def keep_best(problem: Problem, final: Trajectory, checkpoints, known: dict | None = None
              ) -> tuple[Trajectory, dict]:
    """The cheapest answer among the checkpoints and the final one whose replay is feasible (its
    credited cost decides; within a relative ``TIE`` the later answer stands); the final answer when
    none is.  Answers that may set a trial's best (:func:`mintex.physics.evaluate.may_set_best`: with the
    box, samples in it) come first: a cheaper answer that leaves the box is kept only when no other is
    feasible.  Checkpoints made before the PMP loss trained anything (``UNTRAINED``: the fit to the
    initial guesses) are not candidates, so the answer is always a network trained by that loss.
    ``known``: label -> (feasible, cost, best-eligible) of answers already replayed (read and filled in, so a
    caller that asks again replays only the new ones; labels must be unique, the final answer's is "final").
    Returns (trajectory, info): ``kept`` (the checkpoint's label or "final"), ``feasible`` (whether
    the kept answer is) and ``replays`` ([label, feasible, credited cost] per answer tried)."""
    known = {} if known is None else known
    tried = [(c.label, c.trajectory) for c in trained(checkpoints)] + [("final", final)]
    replays, best = [], ("final", final, float("inf"), False)
    for label, traj in reversed(tried):  # latest first: an earlier answer must be cheaper by more than TIE
        if label not in known:
            ev = replay_check(problem, traj)
            known[label] = (bool(ev.feasible), float(ev.credited_cost), bool(ev.best_eligible))
        feasible, cost, eligible = known[label]
        replays.append([label, feasible, cost])
        better = eligible > best[3] or (eligible == best[3] and cost < best[2] * (1.0 - TIE))
        if feasible and better:
            best = (label, traj, cost, eligible)
    return best[1], {"kept": best[0], "feasible": best[2] < float("inf"), "replays": replays[::-1]}
