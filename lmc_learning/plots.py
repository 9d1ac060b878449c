"""Diagnostic figures of a fitted :class:`~lmc_learning.lmc.LMCLearner` (matplotlib, Agg backend, PNG).

* :func:`plot_disc` -- the projection disc with every quadrilateral (coloured per demonstration, free-space
  samples dashed), the coarse vote heat map, the winning vote cell, the inliers' intersection polygon and its
  Chebyshev centre (the desired direction);
* :func:`plot_demos_3d` -- the demonstrations in 3-D with the learned direction and compliant axes;
* :func:`save_plots` -- both, for translation and rotation, into a directory.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402


def plot_disc(part, path, title=None):
    """PNG of the sector vote of one part (``learner.translation_`` or ``.rotation_``); returns the path.

    Parameters
    ----------
    part : lmc_learning.lmc.MotionLMC
        Must have a ``vote_`` (it moved and was not 3-DoF compliant).
    path : str or Path
    """
    vote = part.vote_
    if vote is None:
        raise ValueError(f"{part.kind_}: no sector vote to plot (no motion or 3-DoF compliant)")
    # left: every demo's sectors; right: the votes around the winner (where the answer is decided)
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11.5, 6.0))
    ext = [vote.grid_x[0], vote.grid_x[-1], vote.grid_y[0], vote.grid_y[-1]]
    cmap = plt.get_cmap("tab10")
    h = vote.cell / 2
    wx, wy = vote.winner
    poly = vote.intersection_polygon()
    handles = []
    for a in (ax, az):
        a.add_patch(plt.Circle((0, 0), 1.0, fill=False, color="k", lw=0.8))
        for j in np.unique(vote.demo_index):
            for free, ls in ((False, "-"), (True, "--")):
                m = (vote.demo_index == j) & (vote.is_free == free)
                if m.any():
                    a.add_collection(PolyCollection(vote.quads[m], facecolors="none", edgecolors=cmap(j % 10),
                                                    linewidths=0.3, linestyles=ls, alpha=0.35))
        if len(poly) >= 3:
            a.fill(poly[:, 0], poly[:, 1], facecolor="red", alpha=0.3, edgecolor="red", lw=1.5, zorder=4)
        a.add_patch(plt.Rectangle((wx - h, wy - h), 2 * h, 2 * h, fill=False, edgecolor="orange", lw=2.5,
                                  zorder=5))
        a.plot(*vote.center, marker="*", color="darkred", ms=14, mec="white", zorder=6)
        a.set_aspect("equal")
        a.set_xlabel("disc e1")
        a.set_ylabel("disc e2")
    handles += [plt.Line2D([], [], color=cmap(j % 10), label=f"demo {j} sectors (dashed: free space)")
                for j in np.unique(vote.demo_index)]
    handles += [plt.Rectangle((0, 0), 1, 1, fill=False, edgecolor="orange", lw=2.5, label="winning cell"),
                plt.Rectangle((0, 0), 1, 1, facecolor="red", alpha=0.3, edgecolor="red",
                              label="intersection of inliers"),
                plt.Line2D([], [], marker="*", color="darkred", ls="none", ms=12, label="Chebyshev centre")]
    lo = np.minimum(vote.quads.reshape(-1, 2).min(0), vote.center) - 0.05
    hi = np.maximum(vote.quads.reshape(-1, 2).max(0), vote.center) + 0.05
    ax.set_xlim(max(lo[0], -1.05), min(hi[0], 1.05))
    ax.set_ylim(max(lo[1], -1.05), min(hi[1], 1.05))
    ax.set_title("all sectors")
    im = az.imshow(vote.votes, origin="lower", extent=ext, cmap="viridis", aspect="auto", zorder=0,
                   interpolation="nearest")
    fig.colorbar(im, ax=az, shrink=0.8, label="votes")
    r = max(8 * vote.cell, 1.5 * float(np.ptp(poly, axis=0).max()) if len(poly) >= 3 else 0.0)
    az.set_xlim(wx - r, wx + r)
    az.set_ylim(wy - r, wy + r)
    az.set_title("votes near the winning cell")
    status = "desired direction" if part.desired_direction_ is not None else "NO desired direction"
    fig.suptitle(title or f"{part.kind_}: {status}, inliers {vote.inlier_fraction:.2f}, "
                          f"eps {np.rad2deg(part.eps_ or 0):.1f} deg")
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_demos_3d(demos, learner, path, title=None):
    """PNG of the TCP paths (world frame) with the learned translational direction and compliant axes.

    Parameters
    ----------
    demos : list of lmc_msgs_py.demo.Demo
    learner : fitted lmc_learning.lmc.LMCLearner
    path : str or Path
    """
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("tab10")
    pts = []
    for j, d in enumerate(demos):
        p = np.asarray(d.position_world)
        p = p[np.all(np.isfinite(p), axis=1)]
        pts.append(p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=cmap(j % 10), lw=1.0, label=d.name or f"demo {j}")
        ax.scatter(*p[0], color=cmap(j % 10), s=12)
    allp = np.vstack(pts)
    c = allp.mean(axis=0)
    span = float(np.ptp(allp, axis=0).max()) or 0.1
    tr = learner.translation_
    if tr.desired_direction_ is not None:
        ax.quiver(*c, *(0.5 * span * tr.desired_direction_), color="red", lw=2.5, label="desired direction")
    for k, a in enumerate(tr.compliant_axes_):
        seg = np.vstack([c - 0.4 * span * a, c + 0.4 * span * a])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="green", lw=2.0, ls="--",
                label="compliant axes" if k == 0 else None)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    lo, hi = c - 0.6 * span, c + 0.6 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_title(title or f"translation: {len(tr.compliant_axes_)} compliant axes"
                 + (", 3-DoF compliant" if tr.three_dof_ else ""))
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def save_plots(learner, demos, directory, prefix="lmc"):
    """Write ``{prefix}_disc_translation.png``, ``{prefix}_disc_rotation.png`` (where a vote exists) and
    ``{prefix}_demos_3d.png`` into ``directory``; returns the list of paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for part in (learner.translation_, learner.rotation_):
        if part.vote_ is not None:
            out.append(plot_disc(part, directory / f"{prefix}_disc_{part.kind_}.png"))
    out.append(plot_demos_3d(demos, learner, directory / f"{prefix}_demos_3d.png"))
    return out
