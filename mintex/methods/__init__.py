"""What several solvers share, so that no solver imports another: :mod:`.shooting` (indirect shooting and
wall arcs: ``shooting-scipy``, ``shooting-gekko``, ``pinn-shooting``) and :mod:`.transcription` (the CasADi
Hermite-Simpson NLP: ``collocation``, ``reference``)."""
