"""Reports made from a run's rows: :mod:`.build` (``python -m mintex.report``: the tables, figures and
index.md), the paper's tables (:mod:`.tables`), success against tolerance (:mod:`.success`), performance
profiles (:mod:`.profiles`), accuracy against time (:mod:`.work_precision`), figures (:mod:`.figures`) and
trajectory plots (:mod:`.plotting`)."""
