"""Small I/O helpers: atomic file writes and the run environment (versions, machine).

Every results file mintex writes goes through :func:`atomic_write_text` (write to a
temporary file in the same folder, fsync, rename), so a crash never leaves a
half-written file behind.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path

from mintex.problem.spec import Problem
from mintex.problem.trajectory import Trajectory

TRACKED_PACKAGES = ("mintex", "numpy", "scipy", "torch", "casadi", "gekko", "pandas",
                    "matplotlib", "scikit-fmm", "tqdm", "dask", "distributed")


def atomic_write_text(path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, default=_jsonable) + "\n")


def _jsonable(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def package_versions() -> dict[str, str | None]:
    out = {}
    for name in TRACKED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine_info() -> dict:
    info = {"python": sys.version.split()[0], "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import torch

        info["cuda"] = torch.cuda.is_available()
        if info["cuda"]:
            info["gpu"] = torch.cuda.get_device_name(0)
        info["torch_threads"] = torch.get_num_threads()
    except ImportError:
        info["cuda"] = False
    return info


def write_trajectory_csv(path, problem: Problem, traj: Trajectory) -> None:
    """The trajectory CSV (:func:`mintex.physics.evaluate.trajectory_table`'s columns), written atomically."""
    import numpy as np

    from mintex.physics.evaluate import trajectory_table

    cols = trajectory_table(problem, traj)
    names = list(cols)
    rows = np.column_stack([cols[k] for k in names])
    lines = [",".join(names)] + [",".join(f"{v:.10g}" for v in r) for r in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")
