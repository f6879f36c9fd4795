"""mintex: a benchmark harness for minimum threat exposure trajectory optimization.

Packages by role: :mod:`mintex.problem` (what is solved), :mod:`mintex.physics` (the PMP and the one
evaluator), :mod:`mintex.run` (the solver contract, the runner's parts), :mod:`mintex.report` (tables and
figures from rows), :mod:`mintex.neural` (the neural and physics-informed solvers), :mod:`mintex.methods`
(what several solvers share); the classical solvers are the package :mod:`baselines`.  The commands:
``python -m mintex.compare``, ``mintex.solve``, ``mintex.report``, ``mintex.merge``, ``mintex.train``.
"""
