"""Running solvers: the solver contract and registry (:mod:`.solvers`), options (:mod:`.options`), killable
solver processes (:mod:`.isolation`), labels and repeats (:mod:`.variants`), result rows (:mod:`.rows`),
executors (:mod:`.executors`), the run folder (:mod:`.runstore`), progress (:mod:`.progress`), files and
versions (:mod:`.io`) and command-line plumbing (:mod:`.cli`).  The commands themselves are
:mod:`mintex.compare`, :mod:`mintex.solve` and :mod:`mintex.merge`."""
