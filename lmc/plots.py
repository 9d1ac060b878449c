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
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(x[:, 0], x[:, 1], x[:, 2], c=demo.t, s=2, cmap="viridis")
    fig.colorbar(sc, ax=ax, shrink=0.6, label="t [s]")
    span = float(np.ptp(x, axis=0).max()) or 0.05
    fmax = float(np.linalg.norm(f, axis=1).max()) or 1.0
    idx = np.linspace(0, len(x) - 1, n_arrows).astype(int)
    for i in idx:
        if np.linalg.norm(f[i]) > 0.5:
            d = f[i] / fmax * 0.3 * span
            ax.quiver(x[i, 0], x[i, 1], x[i, 2], d[0], d[1], d[2], color="tab:red", linewidth=0.8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title or f"{demo.name}: path, force arrows (red, max {fmax:.1f} N)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
