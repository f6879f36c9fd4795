"""Write the example gridded threat map: examples/radar.json and its values file examples/radar.npy.

Four radar sites on the paper's 30 m workspace, each with the radar equation's 1/r^4 detection power
(saturating near the site, faded to 0 at its range), summed, over a floor of 1 (mintex.problem.gridmaps.radar_map;
no downloaded data), on a 0.25 m grid of [-22.5, 22.5]^2: the workspace and the margin that paths may
use without the box constraint.  The problem file names the values file relative to itself:

    python examples/make_radar.py
    python -m mintex.solve examples/radar.json --solver collocation --plot out.png
"""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mintex.problem.gridmaps import RADARS, radar_map  # noqa: E402


def main() -> None:
    here = Path(__file__).resolve().parent
    field = radar_map()
    np.save(here / "radar.npy", field.grid.values)
    problem = {
        "workspace": [[-15.0, 15.0], [-15.0, 15.0]], "speed": 10.0, "lam": 0.0,
        "field": {"kind": "static", "base": field.base, "scale": field.scale,
                  "grid": {"x1": list(field.grid.x1), "x2": list(field.grid.x2), "values": "radar.npy"}},
        "start": [-13.0, -2.0], "goal": [13.0, 3.0],
    }
    (here / "radar.json").write_text(json.dumps(problem, indent=1) + "\n")
    print(f"wrote {here / 'radar.json'} and radar.npy ({len(RADARS)} sites, grid {field.grid.values.shape})")


if __name__ == "__main__":
    main()
