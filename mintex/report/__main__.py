"""``python -m mintex.report runs/NAME``: see :mod:`mintex.report.build`."""

import sys

from mintex.report.build import main
from mintex.run.cli import run_main

sys.exit(run_main(main, prog="mintex.report"))
