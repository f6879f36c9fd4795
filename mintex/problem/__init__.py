"""What is solved: the problem spec (:mod:`.spec`), threat fields written once for numpy, torch and CasADi
(:mod:`.threat`), gridded fields (:mod:`.gridfield`, :mod:`.spline`, :mod:`.gridmaps`), the presets and
their data (:mod:`.presets`, ``data/``), problem files (:mod:`.loader`), seeded endpoint pairs
(:mod:`.pairs`) and what a solver returns (:mod:`.trajectory`).  Imports nothing else of mintex."""
