"""The 2-D study of the low-gravity controller (thesis §2.4), as a small numpy model, and the stability map of
the sampled positive-feedback loop over K_RI and the loop rate.

**Contact model.** In the x-z plane a tool (a point of apparent mass ``M``) comes down onto the 45° side of a
free object (mass ``m``, sliding on the table along x without friction: the air bearing on). The tool runs an
impedance law: stiffness ``K`` (N/m) along z toward an equilibrium that moves down at ``ν`` = 30 mm/s, none
along x (the compliant axis), damping ``D`` (N s/m) on both. The contact is a unilateral spring-damper along
the side's normal (``k_c`` = 1e4 N/m, ``c_c`` = 20 N s/m). The tool arrives at the side moving at ``ν``. Per
run: the peak contact force within 1 s of first contact. The low-gravity controller's effect on the tool
is a smaller ``M`` across the force-controlled direction (``M / (1 + K_RI)``), so the mass ratio ``M / m``
is the axis it moves along.

**Stability map.** :func:`lmc_control.low_gravity.k_ri_bound` over loop rates and contact stiffnesses (tool
Λ = 1 kg, an object of 2 kg, contact damping ratio 0.2): the largest stable ``K_RI``.

Run: ``python benchmarks/low_gravity_2d.py [--json OUT] [--plot FILE.png]``. Semi-implicit Euler at 50 µs,
all parameter sets of one sweep at once (vectorised); a few seconds.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

SLOPE = math.radians(45.0)
NORMAL = np.array([-math.sin(SLOPE), math.cos(SLOPE)])  # out of the side, toward the tool (x, z)
BASE = {"mass_ratio": 1.0, "stiffness": 500.0, "damping": 50.0}
SWEEPS = {"mass_ratio": [0.1, 0.25, 0.5, 1.0, 2.0, 4.0], "stiffness": [100.0, 300.0, 1000.0, 3000.0],
          "damping": [10.0, 30.0, 100.0, 300.0]}
OBJECT_MASS = 2.0  # kg
SPEED = 0.03  # m/s
CONTACT = (1.0e4, 20.0)  # N/m, N s/m


def peak_contact_force(mass_ratio, stiffness, damping, object_mass=OBJECT_MASS, speed=SPEED, contact=CONTACT,
                       duration=1.0, dt=5e-5):
    """Peak contact force (N) and object displacement (m) of the 2-D model for arrays of parameters.

    Parameters
    ----------
    mass_ratio, stiffness, damping : array_like, shape (n,)
        ``M / m`` (dimensionless), ``K`` (N/m), ``D`` (N s/m), broadcast together.
    object_mass : float
        ``m``, kg.
    speed : float
        ``ν``, m/s: the equilibrium's descent and the tool's speed at first contact.
    contact : (float, float)
        Contact stiffness (N/m) and damping (N s/m).
    duration : float
        s simulated from first contact.

    Returns
    -------
    peak : array, shape (n,)
        N.
    displacement : array, shape (n,)
        m, of the object along x at the end.
    """
    r, K, D = np.broadcast_arrays(np.asarray(mass_ratio, float), np.asarray(stiffness, float),
                                  np.asarray(damping, float))
    M = r * object_mass
    n = r.size
    k_c, c_c = contact
    p = np.zeros((n, 2))  # tool (x, z), contact point of the side at the origin at t = 0
    v = np.tile([0.0, -speed], (n, 1))
    z_d = np.zeros(n)  # the equilibrium starts at the tool: the push grows as it runs ahead
    xo = np.zeros(n)
    vo = np.zeros(n)
    peak = np.zeros(n)
    for _ in range(int(round(duration / dt))):
        rel = p - np.stack([xo, np.zeros(n)], axis=1)
        depth = -(rel @ NORMAL)  # > 0: the tool is inside the side
        rate = -((v - np.stack([vo, np.zeros(n)], axis=1)) @ NORMAL)
        f = np.where(depth > 0, np.maximum(k_c * depth + c_c * rate, 0.0), 0.0)
        peak = np.maximum(peak, f)
        f_tool = f[:, None] * NORMAL
        u = np.stack([-D * v[:, 0], K * (z_d - p[:, 1]) - D * v[:, 1]], axis=1)
        v = v + dt * (u + f_tool) / M[:, None]
        p = p + dt * v
        vo = vo + dt * (-f_tool[:, 0]) / object_mass
        xo = xo + dt * vo
        z_d = z_d - speed * dt
    return peak.reshape(r.shape), xo.reshape(r.shape)


def study():
    """Each parameter swept with the others at :data:`BASE`; returns the sweeps with peaks and displacements."""
    out = {"base": BASE, "object_mass": OBJECT_MASS, "speed": SPEED, "contact": list(CONTACT), "sweeps": {}}
    for key, values in SWEEPS.items():
        args = {k: np.full(len(values), v) for k, v in BASE.items()}
        args[key] = np.asarray(values, float)
        peak, disp = peak_contact_force(args["mass_ratio"], args["stiffness"], args["damping"])
        out["sweeps"][key] = {"values": values, "peak_force": [round(float(x), 3) for x in peak],
                              "object_displacement_mm": [round(1e3 * float(x), 3) for x in disp]}
    return out


def stability_map(rates=(100.0, 250.0, 500.0, 1000.0, 2000.0), stiffnesses=(1e3, 1e4, 1e5, 1e6),
                  apparent_mass=1.0, object_mass=2.0, damping_ratio=0.2):
    """The largest stable K_RI per (loop rate, contact stiffness), and the rigid-contact bound."""
    from lmc_control.low_gravity import k_ri_bound, rigid_k_ri_bound

    rows = []
    for k in stiffnesses:
        c = 2 * damping_ratio * math.sqrt(k * apparent_mass)
        rows.append({"contact_stiffness": k, "contact_damping": round(c, 3),
                     "k_ri_bound": [round(k_ri_bound(rate, apparent_mass, k, object_mass, c), 3) for rate in rates]})
    return {"rates": list(rates), "apparent_mass": apparent_mass, "object_mass": object_mass,
            "damping_ratio": damping_ratio, "rows": rows,
            "rigid_bound": rigid_k_ri_bound(apparent_mass, object_mass),
            "rigid_bound_fixed": rigid_k_ri_bound(apparent_mass)}


def plot(result, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    labels = {"mass_ratio": "mass ratio M / m", "stiffness": "stiffness K, N/m", "damping": "damping D, N s/m"}
    for ax, (key, s) in zip(axes, result["study"]["sweeps"].items()):
        ax.plot(s["values"], s["peak_force"], "o-")
        ax.set_xscale("log")
        ax.set_xlabel(labels[key])
        ax.set_ylabel("peak contact force, N")
        ax.set_ylim(bottom=0.0)  # from zero: a 1 % change must look like one
        ax.grid(alpha=0.3)
    st = result["stability"]
    ax = axes[3]
    for row in st["rows"]:
        ax.plot(st["rates"], row["k_ri_bound"], "o-", label=f"k_c {row['contact_stiffness']:.0e} N/m")
    ax.axhline(st["rigid_bound"], color="k", ls="--", lw=1, label="rigid contact 1 + Λ/m")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("loop rate, Hz")
    ax.set_ylabel("largest stable K_RI")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle("2-D low-gravity study: peak force vs mass ratio, stiffness, damping; K_RI stability map",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default=None, metavar="OUT")
    ap.add_argument("--plot", default=None, metavar="FILE.png")
    a = ap.parse_args(argv)
    result = {"study": study(), "stability": stability_map()}
    for key, s in result["study"]["sweeps"].items():
        print(f"{key:>10}: " + ", ".join(f"{v:g} -> {f:.2f} N ({d:.1f} mm)" for v, f, d in
                                          zip(s["values"], s["peak_force"], s["object_displacement_mm"])))
    st = result["stability"]
    print("K_RI bound (rows: contact stiffness; columns: loop rate " + ", ".join(f"{r:g}" for r in st["rates"])
          + " Hz); rigid contact: " + f"{st['rigid_bound']:.3g}")
    for row in st["rows"]:
        print(f"  k_c {row['contact_stiffness']:.0e}: " + ", ".join(f"{b:g}" for b in row["k_ri_bound"]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(result, fh, indent=1)
        print(f"wrote {a.json}")
    if a.plot:
        plot(result, a.plot)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
