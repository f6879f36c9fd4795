"""The classical solvers, one module each (discovered by :mod:`mintex.run.solvers`): ``collocation``,
``reference``, ``shooting-scipy``, ``shooting-gekko``.  Installed as the top-level package ``baselines``."""
