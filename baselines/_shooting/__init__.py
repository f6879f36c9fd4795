"""The shooting code shared by ``shooting-scipy``, ``shooting-gekko`` and ``pinn-shooting``, by role.

:mod:`.ode` (the two ODEs, compiled once per field), :mod:`.sweep` (the sweep primitives),
:mod:`.newton` (batched Newton, ``least_squares`` polish), :mod:`.heading_sweep`, :mod:`.static` and
:mod:`.costate` (the two shooting methods), :mod:`.interior` (the interior-extremal search), and
:mod:`.wall_geometry`, :mod:`.wall_sweep`, :mod:`.wall_chains`, :mod:`.wall_arcs` (the wall-riding
extremals of static fields).  The package's name starts with an underscore, so the solver registry
(:mod:`mintex.solvers`) does not import it as a solver module.

See docs/shooting.md (Implementation notes).
"""
