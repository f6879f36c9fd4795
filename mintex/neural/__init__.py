"""The neural and physics-informed solvers, one module each: :mod:`.per_pair` (``pinn``, ``neural-direct``),
:mod:`.conditioned` (``pinn-x0``, ``pinn-pair``, ``nn-x0``, ``nn-pair``), :mod:`.ponn` (``ponn``) and
:mod:`.pinn_shooting` (``pinn-shooting``).  Their libraries: :mod:`.pinn` (the PINN networks, losses and
training recipes), :mod:`.recipes` (recipes by method and preset), :mod:`.direct` (neural-direct's
training) and :mod:`.ponn_core` (the X-TFC least squares).  A solver module imports libraries, never
another solver module."""
