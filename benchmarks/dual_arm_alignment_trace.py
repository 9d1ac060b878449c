"""One trial of ``lmc bench dual-arm`` traced: which arm turns, how fast, against what moment, and the damping
the joint friction puts on a turn about the tooltip (docs/DUAL_ARM.md, "Why C aligns like B").

The trial is the bench's (:func:`lmc.bench.dual_arm.run_dual_trial` with the progress jam rule and the
executors' stall rule held off), start offset ``--start`` of the bench's seeded offsets, with a recorder every
``--every`` control cycles. Per arm, over the cycles in contact: the contact moment about the tilt axis at the
TCP, the TCP's turn rate about it, the friction power, and :func:`lmc.bench.dual_arm.pivot_damping` at the
arm's posture (the TCP held, and free).

Run: ``python benchmarks/dual_arm_alignment_trace.py --config C --theta 8 [--start 0] [--friction identified]
[--every 5]``. With ``--friction off`` the damping printed is what the ``identified`` friction would put on
the same postures.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def trace(config, theta, start=0, friction="identified", every=5):
    """The trial's result and its rows ``{"t", "tilt" (deg), "depth" (m), arm: {"force" (N), "moment" (N m),
    "turn_rate" (rad/s), "qdot" (7), "held", "free" (N m s/rad)}}``; the moment and turn rate are about the
    tilt axis (world)."""
    from lmc.bench import dual_arm as da
    from lmc_msgs_py.policy import validate_policy
    from lmc_sim_bridge.worlds.dual_arm import MASTER, SLAVE, TILT_AXIS, insertion_error, relative_tilt

    # friction off: the damping of the identified model, as a property of the posture
    b = np.asarray(da.FRICTION_MODELS["identified" if friction == "off" else friction]["joint_viscous_friction"],
                   float) * np.ones(7)
    z = np.asarray(TILT_AXIS, float)
    rows, k = [], [0]

    def probe(t, master, slave):
        k[0] += 1
        if (k[0] - 1) % every:
            return
        sm, ss = master.state(), slave.state()
        row = {"t": t, "tilt": math.degrees(relative_tilt(sm.quat_xyzw, ss.quat_xyzw)),
               "depth": insertion_error(sm.position_world, ss.position_world, ss.quat_xyzw)[0]}
        for arm, robot, s in ((MASTER, master, sm), (SLAVE, slave, ss)):
            held, free = da.pivot_damping(robot.jacobian(), b, z)
            row[arm] = {"force": float(np.linalg.norm(s.force_world)), "moment": float(s.torque_world @ z),
                        "turn_rate": float(s.angular_velocity_world @ z), "qdot": np.asarray(s.qdot, float),
                        "held": held, "free": free}
        rows.append(row)

    pol = da.config_policy(config)
    for ph in pol["phases"]:
        ph["execution"] = {**(ph.get("execution") or {}), "stall_time": da.MAX_TIME}
    offset = tuple(da.start_offsets(max(10, start + 1), 0)[start])
    res = da.run_dual_trial(da.split_policy(validate_policy(pol)), theta, offset,
                            friction=False if friction == "off" else friction,
                            jam_rule=da.PROGRESS_JAM, probe=probe)
    return res, rows, b


def main(argv=None):
    from lmc.bench import dual_arm as da
    from lmc_sim_bridge.worlds.dual_arm import MASTER, SLAVE

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="C", choices=da.CONFIG_NAMES)
    ap.add_argument("--theta", type=float, default=8.0, help="start tilt, deg")
    ap.add_argument("--start", type=int, default=0, help="index of the bench's seeded start offsets")
    ap.add_argument("--friction", default="identified", choices=(*da.FRICTION_MODELS, "off"),
                    help="joint friction of both arms (off: the damping printed is the identified model's)")
    ap.add_argument("--every", type=int, default=5, help="control cycles between samples")
    a = ap.parse_args(argv)
    for flag, bad, expected, got in (("--start", a.start < 0, "an index >= 0", a.start),
                                     ("--every", a.every < 1, "cycles >= 1", a.every),
                                     ("--theta", not 0 <= a.theta <= 30, "deg in [0, 30]", a.theta)):
        if bad:
            print(f"{flag}: expected {expected}, got {got}", file=sys.stderr)
            return 2
    res, rows, b = trace(a.config, a.theta, a.start, a.friction, a.every)
    print(f"{a.config} at {a.theta:g} deg, start {a.start}, friction {a.friction}: {res['reason']}, "
          f"time {res['time']} s, at goal depth {res['time_inserted']} s")
    t = np.array([r["t"] for r in rows])
    tilt = np.array([r["tilt"] for r in rows])
    contact = np.array([r[MASTER]["force"] > 0.5 for r in rows])
    if not contact.any():
        print("no contact")
        return 0
    t_c = t[contact][0]
    marks = [f"< {f * a.theta:g} deg at {t[(t > t_c) & (tilt < f * a.theta)][0]:.2f} s"
             for f in (0.75, 0.5, 0.25) if ((t > t_c) & (tilt < f * a.theta)).any()]
    print(f"first contact at {t_c:.2f} s (tilt {tilt[contact][0]:.2f} deg); tilt " + ", ".join(marks))
    for arm in (MASTER, SLAVE):
        g = {key: np.array([r[arm][key] for r in rows])[contact] for key in ("moment", "turn_rate", "held", "free")}
        qd = np.array([r[arm]["qdot"] for r in rows])[contact]
        rate = np.median(g["turn_rate"])
        print(f"{arm}: contact moment about the tilt axis median {np.median(g['moment']):+.3f} N m; turn rate "
              f"median {math.degrees(rate):+.3f} deg/s (moment / rate {abs(np.median(g['moment']) / rate):.1f} "
              f"N m s/rad); friction power median {1e3 * np.median((b * qd ** 2).sum(axis=1)):.2f} mW; joint "
              f"friction on a turn about the tooltip: TCP held {np.median(g['held']):.2f}, free "
              f"{np.median(g['free']):.2f} N m s/rad")
        print(f"  median |qdot| per joint, rad/s: {np.round(np.median(np.abs(qd), axis=0), 4).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
