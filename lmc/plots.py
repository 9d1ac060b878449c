"""Plots the CLI writes (matplotlib, Agg)."""
from __future__ import annotations

import numpy as np


def plot_demo(demo, path, n_arrows=40, title=None):
    """PNG of a demonstration: tool path in 3-D, coloured by time, with force arrows (environment on tool).

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    path : str or Path
        PNG to write.
    n_arrows : int
        Force arrows drawn at this many evenly spaced samples (only where |F| > 0.5 N).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = demo.position_world
    f = demo.force_world
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(x[:, 0], x[:, 1], x[:, 2], c=demo.t, s=2, cmap="viridis")
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.1, label="t [s]")
    span = float(np.ptp(x, axis=0).max()) or 0.05
    fn = np.linalg.norm(f, axis=1)
    fmax = float(fn.max()) or 1.0
    # arrows scaled to the typical contact force, not an impact spike (a long one is clipped to the span)
    f_ref = float(np.percentile(fn[fn > 0.5], 90)) if np.any(fn > 0.5) else 1.0
    idx = np.linspace(0, len(x) - 1, n_arrows).astype(int)
    for i in idx:
        if fn[i] > 0.5:
            d = f[i] / f_ref * 0.3 * span
            d *= min(1.0, 0.5 * span / np.linalg.norm(d))
            ax.quiver(x[i, 0], x[i, 1], x[i, 2], d[0], d[1], d[2], color="tab:red", linewidth=0.8)
    # one scale on all three axes: a path and its force arrows keep their true angles
    centre, half = (x.max(axis=0) + x.min(axis=0)) / 2, 0.6 * span
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    fig.suptitle(title or f"{demo.name}: tool path (colour: time) and contact force on the tool\n"
                          f"(red arrows, {0.3 * span / f_ref * 1000:.2g} mm per N; max |F| {fmax:.1f} N)",
                 fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
