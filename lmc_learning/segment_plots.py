"""Per-bag PNGs of a segmentation: pose and wrench over time coloured by phase, the posterior γ below."""
from __future__ import annotations

import re
from pathlib import Path


def save_segment_plots(model, demos, segments, out_dir):
    """One PNG per demo: position (m) and force (N) vs time, phase spans shaded, smoothed posterior γ.

    Parameters
    ----------
    model : lmc_learning.hmm.InputDrivenARHMM
        Fitted; gives γ (``predict_proba``).
    demos : sequence of Demo
    segments : sequence of list of dict
        Per demo, ``{"phase", "t_start", "t_end"}`` (s, the demo's t), as from
        :func:`lmc_learning.multiphase.segment_demos`.
    out_dir : str or Path

    Returns
    -------
    list of Path
    """
    # matplotlib is loaded (and switched to Agg) only when figures are asked for, not with the segmentation
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cmap = plt.get_cmap("tab10")
    paths = []
    for i, (d, segs) in enumerate(zip(demos, segments)):
        gamma = model.predict_proba(d)
        fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
        for ax, data, label in ((axes[0], d.position_world, "position (m, world)"),
                                (axes[1], d.force_world, "force (N, world)")):
            for s in segs:
                ax.axvspan(s["t_start"], s["t_end"], color=cmap(s["phase"] % 10), alpha=0.15, lw=0)
            for k, name in enumerate("xyz"):
                ax.plot(d.t, data[:, k], lw=1, label=name)
            ax.set_ylabel(label)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)  # off the data
        for k in range(gamma.shape[1]):
            axes[2].plot(d.t, gamma[:, k], color=cmap(k % 10), lw=1.2, label=f"HMM phase {k}")
        axes[2].set_ylabel("posterior γ")
        axes[2].set_ylim(-0.05, 1.05)
        axes[2].set_xlabel("t (s from the first pose message)")
        axes[2].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        axes[0].set_title(f"{d.name}: " + ", ".join(f"{s['phase']}@{s['t_start']:.2f}s" for s in segs),
                          fontsize=9)
        fig.tight_layout()
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(str(d.name)).name or f"demo{i}")
        p = out_dir / f"segments_{i:02d}_{stem}.png"
        fig.savefig(p, dpi=90, bbox_inches="tight")
        plt.close(fig)
        paths.append(p)
    return paths
