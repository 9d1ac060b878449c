"""PNG figures of search paths over the exploration distribution (no pyplot: a bare ``Figure`` with the Agg
canvas, so it works headless and never opens a window)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse

#: colours per method (matplotlib's tab10)
COLOURS = {"tshix": "tab:blue", "ergodic": "tab:orange", "spiral": "tab:green", "random": "tab:purple"}


def distribution_ellipses(ax, distribution, origin_xy, n_stds=(1, 2, 3), colour="0.4"):
    """Draw the x-y ``n_std`` ellipses of every mixture component.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    distribution : lmc_learning.search.SearchDistribution
        Search frame; only x, y are drawn.
    origin_xy : array, shape (2,)
        World position of the search frame's origin (the start), m; the plot is in mm.
    n_stds : sequence of float
    colour : matplotlib colour
    """
    origin = np.asarray(origin_xy, dtype=float)[:2]
    for w, mu, cov in zip(distribution.weights, distribution.means, distribution.covariances):
        vals, vecs = np.linalg.eigh(cov[:2, :2])
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        for k in n_stds:
            ax.add_patch(Ellipse(tuple((mu[:2] + origin) * 1e3), 2e3 * k * np.sqrt(vals[1]),
                                 2e3 * k * np.sqrt(vals[0]), angle=angle, fill=False, color=colour,
                                 lw=0.8, ls="--", alpha=max(0.3, float(w))))


def plot_search_paths(paths, distribution, start_xy, hole_xy, out_png, capture_radius=None, samples=None,
                      title=None, time_budget=None, speed=None):
    """One panel per method: its path (x-y) over the distribution's ellipses, the start and the true hole.

    Parameters
    ----------
    paths : dict
        ``{method: waypoints}``, each an array of shape (m, d), world frame, m.
    distribution : lmc_learning.search.SearchDistribution
        Search frame.
    start_xy : array, shape (2,) or (3,)
        World start (the search frame origin), m.
    hole_xy : array, shape (2,) or (3,)
        World true hole, m.
    out_png : str or Path
        Written (parent directories created).
    capture_radius : float or None
        m; drawn as a circle around the hole.
    samples : array, shape (N, d) or None
        TSHIX samples (world) drawn as dots on its panel.
    title : str or None
    time_budget, speed : float or None
        s, m/s; with both, each path is cut where the budget runs out (the rest drawn faint).

    Returns
    -------
    path : Path
    """
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    names = list(paths)
    start = np.asarray(start_xy, dtype=float)[:2]
    hole = np.asarray(hole_xy, dtype=float)[:2]
    lo, hi = distribution.bounding_box(3.5)
    lo, hi = np.minimum(lo[:2], hole - start - 1e-3), np.maximum(hi[:2], hole - start + 1e-3)
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    fig = Figure(figsize=(4.0 * len(names), 4.0 * aspect + 1.2), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        w = np.asarray(paths[name], dtype=float)
        distribution_ellipses(ax, distribution, start)
        colour = COLOURS.get(name, "tab:red")
        if time_budget is not None and speed is not None:
            seg = np.linalg.norm(np.diff(w[:, :2], axis=0), axis=1)
            cut = int(np.searchsorted(np.concatenate([[0], np.cumsum(seg)]), time_budget * speed)) + 1
            ax.plot(w[cut - 1:, 0] * 1e3, w[cut - 1:, 1] * 1e3, color=colour, lw=0.6, alpha=0.25)
            w = w[:cut]
        ax.plot(w[:, 0] * 1e3, w[:, 1] * 1e3, color=colour, lw=0.8)
        if name == "tshix" and samples is not None:
            s = np.asarray(samples)
            ax.plot(s[:, 0] * 1e3, s[:, 1] * 1e3, ".", color="k", ms=1.5)
        ax.plot(*(start * 1e3), "k^", ms=7)
        ax.plot(*(hole * 1e3), "r*", ms=11)
        if capture_radius:
            ax.add_patch(Circle(tuple(hole * 1e3), capture_radius * 1e3, color="r", fill=False, lw=1))
        ax.set_xlim((lo[0] + start[0]) * 1e3, (hi[0] + start[0]) * 1e3)
        ax.set_ylim((lo[1] + start[1]) * 1e3, (hi[1] + start[1]) * 1e3)
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.set_xlabel("x (mm, world)")
        ax.set_ylabel("y (mm, world)")
    # one legend for all panels, below them: inside a panel it would cover a path
    proxies = [Line2D([], [], color="0.4", ls="--", lw=0.8, label="learned distribution: 1, 2, 3 σ"),
               Line2D([], [], color="0.2", lw=0.8, label="executed path (method colour)"),
               Line2D([], [], ls="", marker="^", color="k", ms=7, label="start"),
               Line2D([], [], ls="", marker="*", color="r", ms=11, label="true hole")]
    if capture_radius:
        proxies.append(Line2D([], [], ls="", marker="o", mfc="none", color="r", label="capture radius"))
    if samples is not None and "tshix" in names:
        proxies.append(Line2D([], [], ls="", marker=".", color="k", ms=4, label="TSHIX samples"))
    if time_budget is not None and speed is not None:
        proxies.append(Line2D([], [], color="0.2", lw=0.6, alpha=0.25, label=f"after the {time_budget:g} s budget"))
    fig.legend(handles=proxies, loc="lower center", ncol=min(len(proxies), 4), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0.08 if len(proxies) <= 4 else 0.13, 1, 1))
    fig.savefig(out_png)
    return out_png
