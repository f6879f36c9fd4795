"""The PINN library: networks (:mod:`.networks`), the paper's losses and annealing (:mod:`.losses`), the
recipes' shared pieces (:mod:`.common`), ``pinn --preset fast`` (:mod:`.fast`) and ``--preset paper``
(:mod:`.paper`), the choice of a training's answer (:mod:`.keep`), and the conditioned networks' model and
training (:mod:`.conditioned_model`, :mod:`.conditioned_train`)."""
