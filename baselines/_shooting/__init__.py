"""The shooting code shared by ``shooting-scipy``, ``shooting-gekko`` and ``pinn-shooting``, by role.

- :mod:`.ode`: the reduced heading ODE and the state/co-state ODE, compiled once per field
  (immutable objects bound to one endpoint pair; ``at(problem)`` re-binds them);
- :mod:`.sweep`: the sweep primitives (wavefront crossings, winding, close approaches, the
  level-by-level refinement of ray intervals);
- :mod:`.newton`: the batched damped Newton and the ``least_squares`` polish;
- :mod:`.heading_sweep`: the heading sweep of the static field (candidate extremals);
- :mod:`.static` and :mod:`.costate`: the two shooting methods, (psi0, tf) on the reduced
  heading ODE and (p(0), tf) on the full system;
- :mod:`.interior`: the interior-extremal search that runs either method;
- :mod:`.wall_geometry`, :mod:`.wall_sweep`, :mod:`.wall_chains` and :mod:`.wall_arcs`: the
  wall-riding (state-constrained) extremals of static fields.

The method is described in docs/shooting.md.  The package's name starts with an underscore,
so the solver registry (:mod:`mintex.solvers`) does not import it as a solver module.
"""
