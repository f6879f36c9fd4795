"""Trajectory plots over the threat-field heat map (snapshots for time-varying fields)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mintex.problem import threat  # noqa: E402
from mintex.problem.spec import Problem  # noqa: E402
from mintex.problem.trajectory import Trajectory  # noqa: E402


def frame(problem: Problem, trajectories) -> tuple:
    """The box a figure shows: the workspace, grown to hold every path where the problem lets
    paths leave it (no box constraint), with a 2 % margin beyond the farthest point."""
    (a, b), (c, d) = problem.workspace
    pts = [np.asarray(tr.x, float) for tr in trajectories if tr is not None]
    pts = np.vstack(pts) if pts else np.empty((0, 2))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if problem.box_constraint or not pts.size:
        return problem.workspace
    lo, hi = np.minimum(pts.min(axis=0), [a, c]), np.maximum(pts.max(axis=0), [b, d])
    if (lo >= [a, c]).all() and (hi <= [b, d]).all():
        return problem.workspace
    pad = 0.02 * max(b - a, d - c)
    lo, hi = np.where(lo < [a, c], lo - pad, lo), np.where(hi > [b, d], hi + pad, hi)
    return ((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])))


def draw_field(ax, problem: Problem, t: float = 0.0, n: int = 200, vmax: float | None = None, box=None):
    """The heat map of c on ``box`` (default the workspace); a larger box shows the workspace dashed."""
    box = problem.workspace if box is None else box
    X1, X2, C = threat.grid(problem.field, box, n, t)
    (a, b), (c, d) = box
    im = ax.imshow(C, origin="lower", extent=(a, b, c, d), cmap="viridis", vmax=vmax, aspect="equal")
    if box != problem.workspace:
        (a, b), (c, d) = problem.workspace
        ax.plot([a, b, b, a, a], [c, c, d, d, c], "--", color="white", lw=1, label="workspace")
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
    box = frame(problem, trajectories.values())
    vmax = max(float(threat.grid(problem.field, box, 120, t)[2].max()) for t in times)
    for ax, t in zip(axes[0], times):
        im = draw_field(ax, problem, t, vmax=vmax, box=box)
        for k, (name, tr) in enumerate(trajectories.items()):
            line, = ax.plot(tr.x[:, 0], tr.x[:, 1], lw=2, color=f"C{(k + 1) % 10}", label=name)
            if tv:  # where the vehicle is at the snapshot time
                i = int(np.clip(np.searchsorted(tr.t, t), 0, tr.t.size - 1))
                ax.plot(tr.x[i, 0], tr.x[i, 1], "o", color=line.get_color(), mec="white", ms=7)
        draw_endpoints(ax, problem)
        ax.set_title(f"t = {t:.2f} s" if tv else (title or "trajectory"))
        (a, b), (c, d) = box
        ax.set_xlim(a, b)
        ax.set_ylim(c, d)
    axes[0][-1].legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.85, label="threat c(x, t)")
    if title and tv:
        fig.suptitle(title)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
