"""Known-answer problems shared by the collocation and reference tests (so both are checked on the
very same problems, and "reference agrees with collocation" compares like with like)."""

import os

from mintex.problem.spec import RBF, Field, Problem

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WS = ((-15.0, 15.0), (-15.0, 15.0))
# Uniform field with lam > 0 and v != 10 so both enter the exact answer (lam + base) |xf - x0| / v.
UNIFORM = Problem(WS, 2.0, 0.5, Field("static", (), 1.0, 5.0), (-6.0, -3.0), (7.0, 4.0))
# One isotropic peak centred on the start-goal segment: two mirror-image optimal detours.
PEAK = Problem(WS, 10.0, 0.0, Field("static", (RBF(1.0, (0.0, 0.0), ((0.25, 0.0), (0.0, 0.25))),), 1.0, 5.0),
               (-8.0, 0.0), (8.0, 0.0))
