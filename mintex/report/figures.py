"""Report figures (each saved as PNG and PDF): the paper's per-trial panel (Figs. 1-2),
all solvers' paths for one trial, a multi-path figure (Fig. 3) and box plots.

The necessary-condition curves use :func:`mintex.physics.evaluate.trajectory_table` (H, dH/dpsi,
co-states, recovered the evaluator's way when a solver has none), so the figures show
what the evaluator scores.  Derivatives are those of cubic splines through the samples.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import cumulative_trapezoid  # noqa: E402
from scipy.interpolate import CubicSpline, make_interp_spline  # noqa: E402

from mintex.physics.evaluate import trajectory_table  # noqa: E402
from mintex.problem import threat  # noqa: E402
from mintex.problem.spec import Problem  # noqa: E402
from mintex.problem.trajectory import Trajectory  # noqa: E402
from mintex.report.plotting import draw_endpoints, draw_field, frame, plot_trajectories  # noqa: E402


def tidy_log_axes(fig) -> None:
    """Log axes get labels at decades only (and at 2 and 5 times them where the axis spans less than two
    decades), at most about eight, and unlabelled minor ticks: matplotlib labels the minor ticks of a
    narrow log axis, and those labels overlap."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

    for ax in fig.axes:
        for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
            if scale != "log":
                continue
            lo, hi = sorted(axis.get_view_interval())
            narrow = lo > 0 and np.log10(hi / lo) < 2
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0) if narrow else (1.0,), numticks=8))
            axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
            axis.set_minor_formatter(NullFormatter())


def save(fig, stem) -> list[str]:
    """Save fig as stem.png and stem.pdf (log axes tidied: :func:`tidy_log_axes`); returns the file names."""
    tidy_log_axes(fig)
    stem = Path(stem)
    names = []
    for ext in ("png", "pdf"):
        path = stem.with_suffix(f".{ext}")
        fig.savefig(path, dpi=100)  # layout is set by tight_layout (a tight bbox would render twice)
        names.append(path.name)
    plt.close(fig)
    return names


def _deriv(t, y):
    spl = CubicSpline(t, y) if t.size >= 4 else make_interp_spline(t, y, k=min(3, t.size - 1))
    return spl(t, 1)


def conditions(problem: Problem, traj: Trajectory) -> dict[str, np.ndarray]:
    """Samples of the quantities of the paper's Figs. 1-3 along one trajectory."""
    cols = trajectory_table(problem, traj)
    t, f, v = traj.t, problem.field, problem.speed
    x1, x2, psi = cols["x1"], cols["x2"], cols["psi"]
    c1, c2 = threat.gradient(f, x1, x2, t)
    ct = np.broadcast_to(threat.time_derivative(f, x1, x2, t), t.shape).astype(float)
    H = cols["hamiltonian"]
    # Necessary condition on H: 0 for a static field; H(t) = -int_t^tf dc/dt ds for a time-varying one.
    if f.time_varying:
        acc = cumulative_trapezoid(ct, t, initial=0.0)
        Hd = -(acc[-1] - acc)
    else:
        Hd = np.zeros_like(t)
    return {
        "t": t, "x1": x1, "x2": x2, "H": H, "H_d": Hd, "dH_dt": _deriv(t, H), "dc_dt": ct,
        "dH_dpsi": cols["control_constraint"],
        "dp1_dt": _deriv(t, cols["p1"]), "dp2_dt": _deriv(t, cols["p2"]),
        "-dc_dx1": -np.broadcast_to(c1, t.shape), "-dc_dx2": -np.broadcast_to(c2, t.shape),
        "dx1_dt": _deriv(t, x1), "dx2_dt": _deriv(t, x2),
        "v_cos_psi": v * np.cos(psi), "v_sin_psi": v * np.sin(psi),
    }


def _pair(ax, t, got, want, got_label, want_label, title):
    ax.plot(t, want, "k--", lw=1.6, label=want_label)
    ax.plot(t, got, "C1", lw=1.4, label=got_label)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)


def _heat(ax, problem: Problem, traj_by_label: dict, t: float = 0.0, numbered: bool = False):
    box = frame(problem, traj_by_label.values())
    draw_field(ax, problem, t, n=150, box=box)
    for k, (label, tr) in enumerate(traj_by_label.items()):
        ax.plot(tr.x[:, 0], tr.x[:, 1], lw=2, color=f"C{(k + 1) % 10}", label=label)
        if numbered:
            ax.plot(tr.x[0, 0], tr.x[0, 1], "o", color=f"C{(k + 1) % 10}", mec="white", ms=7)
            ax.plot(tr.x[-1, 0], tr.x[-1, 1], "*", color=f"C{(k + 1) % 10}", mec="white", ms=11)
    if not numbered:
        draw_endpoints(ax, problem)
    ax.legend(fontsize=7, loc="upper left", framealpha=0.8)
    (a, b), (c, d) = box
    ax.set_xlim(a, b)
    ax.set_ylim(c, d)


def trial_panel(problem: Problem, traj: Trajectory, stem, title: str = "") -> list[str]:
    """The paper's Figs. 1-2 for one trajectory: top H and H_d, dH/dt vs dc/dt, the path over
    the heat map, dH/dpsi; bottom co-state and state derivatives against the necessary conditions."""
    q = conditions(problem, traj)
    t = q["t"]
    fig, ax = plt.subplots(2, 4, figsize=(19, 8.2))
    _pair(ax[0, 0], t, q["H"], q["H_d"], "$H$", "$H_d$", "Hamiltonian")
    _pair(ax[0, 1], t, q["dH_dt"], q["dc_dt"], r"$\dot H$", r"$\partial c/\partial t$", "Hamiltonian rate")
    tsnap = 0.5 * traj.tf if problem.field.time_varying else 0.0
    _heat(ax[0, 2], problem, {"path": traj}, tsnap)
    if problem.field.time_varying:
        i = int(np.clip(np.searchsorted(t, tsnap), 0, t.size - 1))
        ax[0, 2].plot(q["x1"][i], q["x2"][i], "o", color="C1", mec="white", ms=8)
    ax[0, 2].set_title(f"trajectory (field at t = {tsnap:.2f} s)", fontsize=10)
    _pair(ax[0, 3], t, q["dH_dpsi"], np.zeros_like(t), r"$\partial H/\partial\psi$", "0",
          r"control condition $\partial H/\partial\psi = 0$")
    _pair(ax[1, 0], t, q["dp1_dt"], q["-dc_dx1"], r"$\dot p_1$", r"$-\partial c/\partial x_1$", "co-state 1")
    _pair(ax[1, 1], t, q["dp2_dt"], q["-dc_dx2"], r"$\dot p_2$", r"$-\partial c/\partial x_2$", "co-state 2")
    _pair(ax[1, 2], t, q["dx1_dt"], q["v_cos_psi"], r"$\dot x_1$", r"$v\cos\psi$", "state 1")
    _pair(ax[1, 3], t, q["dx2_dt"], q["v_sin_psi"], r"$\dot x_2$", r"$v\sin\psi$", "state 2")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save(fig, stem)


def overlay(problem: Problem, trajectories: dict[str, Trajectory], stem, title: str = "") -> list[str]:
    """All solvers' paths for one trial over the heat map (snapshots for time-varying fields)."""
    stem = Path(stem)
    for ext in ("png", "pdf"):
        plot_trajectories(problem, trajectories, stem.with_suffix(f".{ext}"), title=title)
    return [stem.with_suffix(".png").name, stem.with_suffix(".pdf").name]


def multipath(problem: Problem, trajectories: dict[int, Trajectory], stem, title: str = "") -> list[str]:
    """The paper's Fig. 3: several trials' paths (upper left), their Hamiltonians (upper right),
    state dynamics (middle) and co-state dynamics (bottom); superscripts are the trial numbers."""
    fig, ax = plt.subplots(3, 2, figsize=(12, 13))
    _heat(ax[0, 0], problem, {f"path {k}": tr for k, tr in trajectories.items()}, numbered=True)
    ax[0, 0].set_title("sample trajectories", fontsize=10)
    for j, (k, tr) in enumerate(trajectories.items()):
        q = conditions(problem, tr)
        t, col = q["t"], f"C{(j + 1) % 10}"
        ax[0, 1].plot(t, q["H"], color=col, label=f"$H^{{{k}}}$")
        ax[0, 1].plot(t, q["H_d"], "--", color=col, lw=1)
        for a, got, want, g, w in ((ax[1, 0], "dx1_dt", "v_cos_psi", r"\dot x_1", r"v\cos\psi"),
                                   (ax[1, 1], "dx2_dt", "v_sin_psi", r"\dot x_2", r"v\sin\psi"),
                                   (ax[2, 0], "dp1_dt", "-dc_dx1", r"\dot p_1", r"-c_{x_1}"),
                                   (ax[2, 1], "dp2_dt", "-dc_dx2", r"\dot p_2", r"-c_{x_2}")):
            a.plot(t, q[want], "--", color=col, lw=1.6, label=f"${w}^{{{k}}}$")
            a.plot(t, q[got], color=col, lw=1, alpha=0.8, label=f"${g}^{{{k}}}$")
    for a, name in ((ax[0, 1], "Hamiltonians (dashed: $H_d$)"), (ax[1, 0], "state 1"), (ax[1, 1], "state 2"),
                    (ax[2, 0], "co-state 1"), (ax[2, 1], "co-state 2")):
        a.set_title(name, fontsize=10)
        a.set_xlabel("t [s]")
        a.legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save(fig, stem)


def symlog_ticks(lo: float, hi: float, linthresh: float, most: int = 6) -> list[float]:
    """Ticks of a symlog axis over [lo, hi]: 0 and at most ``most`` powers of ten per sign, above
    ``linthresh`` (a label there would touch the one at 0) up to the first at or beyond the data."""
    k0 = int(np.floor(np.log10(linthresh)))
    ticks = [0.0]
    for sign, end in ((1.0, hi), (-1.0, -lo)):
        if end <= linthresh and sign < 0:
            continue
        k1 = max(k0 + 1, int(np.ceil(np.log10(max(end, linthresh)))))
        step = int(np.ceil((k1 - k0) / most))
        ticks += [sign * 10.0 ** k for k in range(k1, k0, -step)]
    return sorted(ticks)


def boxplots(values: dict[str, list[float]], stem, ylabel: str, title: str, log: bool = False,
             symlog: float | None = None) -> list[str]:
    """One box per solver (solvers without values are shown empty).  ``log``: log axis, values <= 0
    left out; ``symlog``: symmetric log axis, linear within +-symlog (zero and negative values kept),
    with the zero line marked, so that one outlier does not flatten the solvers that sit at 0."""
    names = list(values)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(names) + 2), 4.5))
    data = [np.asarray([v for v in values[n] if v is not None and np.isfinite(v)], float) for n in names]
    if log:
        data = [d[d > 0] for d in data]
    ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), names, rotation=20)
    for i, d in enumerate(data, start=1):
        ax.plot(np.full(d.size, i) + np.linspace(-0.12, 0.12, d.size), d, ".", color="C1", alpha=0.6, ms=4)
    if log:
        ax.set_yscale("log")
    elif symlog is not None:
        ax.set_yscale("symlog", linthresh=symlog, linscale=0.5)
        seen = np.concatenate([d for d in data if d.size] or [np.zeros(1)])
        ax.set_yticks(symlog_ticks(float(seen.min()), float(seen.max()), symlog))
        if seen.min() >= 0:  # keep the zero line off the frame
            ax.set_ylim(bottom=-symlog)
        ax.axhline(0.0, color="0.35", lw=0.9, ls="--", zorder=0)
        ax.text(0.01, 0.99, f"dashed: 0; symlog axis, linear within ±{symlog:g}", transform=ax.transAxes,
                fontsize=7, color="0.4", va="top")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save(fig, stem)
