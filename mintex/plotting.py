"""Trajectory plots over the threat-field heat map (snapshots for time-varying fields)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mintex import threat  # noqa: E402
from mintex.problem import Problem  # noqa: E402
from mintex.trajectory import Trajectory  # noqa: E402


def draw_field(ax, problem: Problem, t: float = 0.0, n: int = 200, vmax: float | None = None):
    X1, X2, C = threat.grid(problem.field, problem.workspace, n, t)
    (a, b), (c, d) = problem.workspace
    im = ax.imshow(C, origin="lower", extent=(a, b, c, d), cmap="viridis", vmax=vmax, aspect="equal")
    ax.set_xlabel("$x_1$ [m]")
    ax.set_ylabel("$x_2$ [m]")
    return im


def draw_endpoints(ax, problem: Problem):
    ax.plot(*problem.start, "o", color="white", mec="black", ms=8, label="start", zorder=5)
    ax.plot(*problem.goal, "*", color="red", mec="black", ms=13, label="goal", zorder=5)


def plot_trajectories(problem: Problem, trajectories: dict[str, Trajectory], path,
                      title: str = "", snapshots: int = 3) -> None:
    """Save a figure of the trajectories over the field (PNG or PDF by suffix)."""
    tv = problem.field.time_varying
    tf = max((tr.tf for tr in trajectories.values()), default=1.0)
    times = np.linspace(0.0, tf, snapshots) if tv else np.array([0.0])
    fig, axes = plt.subplots(1, len(times), figsize=(5.2 * len(times), 4.6), squeeze=False)
    vmax = max(float(threat.grid(problem.field, problem.workspace, 120, t)[2].max()) for t in times)
    for ax, t in zip(axes[0], times):
        im = draw_field(ax, problem, t, vmax=vmax)
        for k, (name, tr) in enumerate(trajectories.items()):
            line, = ax.plot(tr.x[:, 0], tr.x[:, 1], lw=2, color=f"C{(k + 1) % 10}", label=name)
            if tv:  # where the vehicle is at the snapshot time
                i = int(np.clip(np.searchsorted(tr.t, t), 0, tr.t.size - 1))
                ax.plot(tr.x[i, 0], tr.x[i, 1], "o", color=line.get_color(), mec="white", ms=7)
        draw_endpoints(ax, problem)
        ax.set_title(f"t = {t:.2f} s" if tv else (title or "trajectory"))
        (a, b), (c, d) = problem.workspace
        ax.set_xlim(a, b)
        ax.set_ylim(c, d)
    axes[0][-1].legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.85, label="threat c(x, t)")
    if title and tv:
        fig.suptitle(title)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
