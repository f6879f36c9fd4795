"""The physics, written once: the PMP right-hand sides (:mod:`.pmp`), the paper's residuals L1-L10
(:mod:`.residuals`), the one evaluator that scores every solver (:mod:`.evaluate`), unit-free copies of a
problem (:mod:`.scaling`), fast marching (:mod:`.eikonal`) and its proved lower bound (:mod:`.lower_bound`).
Depends on :mod:`mintex.problem` only."""
