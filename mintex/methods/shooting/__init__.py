"""The shooting code shared by ``shooting-scipy``, ``shooting-gekko`` and ``pinn-shooting``, by role.

:mod:`.ode` (the two ODEs, compiled once per field), :mod:`.sweep` (the sweep primitives),
:mod:`.newton` (batched Newton, ``least_squares`` polish), :mod:`.heading_sweep`, :mod:`.static` and
:mod:`.costate` (the two shooting methods), :mod:`.interior` (the interior-extremal search), and
:mod:`.wall_geometry`, :mod:`.wall_sweep`, :mod:`.wall_chains`, :mod:`.wall_arcs` (the wall-riding
extremals of static fields), with their options (:mod:`.options`).

See docs/shooting.md (Implementation notes).
"""
