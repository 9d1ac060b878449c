"""``lmc bench low-gravity``: the learned funnel LMC (impedance control) against the low-gravity controller
(eq. 2.6) on a funnel that floats on the table (``floating_funnel``), at several table frictions and masses.

Both methods run the same learned policy and the same approach; at first contact (``|F_m| > 1 N``) the
low-gravity phase takes over (``controller: low_gravity``), the impedance phase carries on. Per trial:

* ``success``: the TCP inside the hole of the funnel *where it is at the end*, settled;
* ``contact_losses``: after first contact, episodes of ``|F_m| < 0.3 N`` lasting at least 20 ms that begin
  and end (contact again) with the ball above the funnel's rim (:class:`ContactLossCounter`): the tool left
  the funnel and came back. The drop of the ball over the rim into the tube, which ends the alignment, is
  not one; ``contact_losses_centre_rule`` counts with the ball's centre above the rim instead, which counts
  a ball that rolls over the rim's edge while its centre is still above it;
* ``displacement_mm`` and ``yaw_change_deg``: how far the funnel moved and turned from the start to the end;
* ``peak_force``: the sim's peak-force filter (the smaller of two consecutive samples, so a one-step impact
  spike of the rigid contact does not count);
* ``time``: sim seconds from the start to the end of the run (the controller done).

The policy is learned from :data:`N_DEMOS` teacher demonstrations on ``--learn-on`` (the floating funnel
itself with the air off, as a person would teach it, or the static funnel) of ``--seed``; the start offsets
come from the same seed, so gains chosen on other seeds were chosen on other starts (docs/LOW_GRAVITY.md).

Everything runs in one process per trial (the sim node's core and the executor's core, no DDS).
"""
from __future__ import annotations

import contextlib
import copy
import json
import math
import time
from pathlib import Path

import numpy as np

from lmc.bench.options import parse_list
from lmc.bench.stats import rate_with_ci

# the physics, the executor and the learner are imported where they are used: ``lmc --help`` builds this
# module's parser without them

METHODS = ("impedance", "low_gravity")
ENGAGE_FORCE = 1.0  # N, first contact: the low-gravity controller takes over
LOSS_FORCE = 0.3  # N, below it after first contact the contact is lost ...
LOSS_TIME = 0.020  # s ... if it stays below that long
APPARENT_MASS = 0.8
"""kg, the arm's Cartesian mass across the funnel axis at the start pose with the tool free to turn (the
smallest eigenvalue of (J_v M^-1 J_v^T)^-1 of the iiwa there, measured 0.78-0.95 kg); the low-gravity gains'
``apparent_mass``."""

LOW_GRAVITY_GAINS = {"force": 3.0, "kp": 0.9, "ki": 5.0, "integral_limit": 5.0, "damping": 10.0,
                     "damping_orthogonal": 100.0, "engage_force": ENGAGE_FORCE, "loop_rate": 500.0,
                     "apparent_mass": APPARENT_MASS, "force_median": 3, "reaction_excluded": 1.0,
                     "reaction_angle": 30.0}
"""The low-gravity phase's gains besides ``k_ri`` and ``object_mass`` (:func:`low_gravity_policy`): 3 N of
contact force; ``kp`` below 1 (against a rigid contact the sampled force loop has the gain ``kp`` per
sample); little damping along W, so the tool can follow a surface that gives way; high damping across W
(the 2-D study's favourable side), so the tool the contact pushes sideways does not run off the side faster
than the 3 N along W can bring it after; the law acting on the median of the last 3 force samples, so the
one-sample impact of the approach on the rigid contact neither pulls the tool back along W nor throws it
sideways through ``k_ri``: chosen on seeds 101-106, disjoint from the benchmark's; and the floor's static
reaction to the tool's own push left out of the positive feedback, in full where the measured normal is
within 15° of ``-W``, fading to none at 30° (``reaction_excluded``, ``reaction_angle``; the controller's own
default is eq. 2.6 as written), so
a light funnel does not drift with the tool on the hole's floor: chosen by a rule fixed beforehand and
confirmed on seeds 113-124 (docs/LOW_GRAVITY.md)."""

LEARN_WORLDS = ("floating_funnel", "funnel")
"""Worlds the bench's policy can be learned on (``--learn-on``): the floating funnel with its defaults (2 kg,
friction 0.3, the air off) or the static funnel."""
N_DEMOS = 4
"""Teacher demonstrations the policy is learned from (even ones above the +x side, odd ones above +y)."""

K_RI_FRACTION = 0.8
"""``k_ri`` = this fraction of the rigid-contact stability bound ``1 + Λ / m`` for the condition's mass."""


def low_gravity_policy(policy, mass, k_ri=None, gains=None):
    """``policy`` (one learned LMC phase) with ``controller: low_gravity``: PI force control of 3 N along the
    LMC's desired direction, positive feedback ``k_ri`` across it (default :data:`K_RI_FRACTION` of the
    rigid-contact bound for an object of ``mass`` kg, :func:`lmc_control.low_gravity.k_ri_bound`).
    ``gains`` (a mapping of ``force_gains`` keys) overrides :data:`LOW_GRAVITY_GAINS`."""
    from lmc_control.low_gravity import k_ri_bound

    out = copy.deepcopy(policy)
    base = {**LOW_GRAVITY_GAINS, **(gains or {})}
    bound = k_ri_bound(base["loop_rate"], base["apparent_mass"], None, mass)
    for ph in out["phases"]:
        ph["controller"] = "low_gravity"
        ph["force_gains"] = {**base, "object_mass": float(mass),
                             "k_ri": float(K_RI_FRACTION * bound if k_ri is None else k_ri)}
    return out


def parse_gains(items):
    """``["damping_orthogonal=40", "force=4"]`` (``--gain``) -> ``{"damping_orthogonal": 40.0, "force": 4.0}``;
    ValueError naming the item for a malformed one or a key that is not a low-gravity gain (``k_ri`` and
    ``object_mass`` have their own options)."""
    from lmc_control.low_gravity import DEFAULT_FORCE_GAINS

    allowed = sorted(set(DEFAULT_FORCE_GAINS) - {"k_ri", "object_mass", "direction"})
    out = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        key = key.strip()
        if not sep or key not in allowed:
            raise ValueError(f"--gain: expected KEY=NUMBER with KEY one of {allowed}, got {item!r}")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"--gain {key}: expected a number, got {value!r}") from None
    return out


def steps_per_command_for(loop_rate):
    """Physics steps of 1 ms per controller update for ``--loop-rate`` (Hz): 1000 / ``loop_rate``, which must
    be an integer >= 1; ValueError naming the option otherwise."""
    steps = 1000.0 / loop_rate if math.isfinite(loop_rate) and loop_rate > 0 else 0.0
    if not (steps >= 1 - 1e-6 and abs(steps - round(steps)) < 1e-3):
        raise ValueError(f"--loop-rate: expected 1000 Hz divided by an integer (1000, 500, 333.33..., 250), got "
                         f"{loop_rate:g}")
    return int(round(steps))


def check_k_ri(k_ri, masses, gains=None):
    """Refuse, before any work, a ``--k-ri`` or ``--gain`` the controller would refuse for one of ``masses``
    (kg): the controller's own check and message (:func:`lmc_control.low_gravity.force_gains`)."""
    from lmc_control.low_gravity import force_gains

    if k_ri is not None and not (math.isfinite(k_ri) and k_ri >= 0):
        raise ValueError(f"--k-ri: expected a number >= 0, got {k_ri}")
    policy = {"phases": [{"translation": {"desired_direction": [0.0, 0.0, -1.0]}}]}
    for m in masses:
        force_gains(low_gravity_policy(policy, m, k_ri, gains)["phases"][0])


def start_offsets(n, seed):
    """``n`` TCP start offsets from the funnel axis (dx, dy, m): radius uniform in 10-25 mm, azimuth uniform."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.010, 0.025, n)
    a = rng.uniform(0.0, 2 * math.pi, n)
    return [(float(ri * math.cos(ai)), float(ri * math.sin(ai))) for ri, ai in zip(r, a)]


class ContactLossCounter:
    """The contact losses of the module doc, from the samples of one trial.

    An episode of ``|F_m| < LOSS_FORCE`` after first contact counts when it lasts ``LOSS_TIME`` or longer and
    the tool is above the rim when it begins and when it ends: the TCP more than ``clearance`` (m) above
    the rim. With ``clearance`` the ball's radius the whole ball is above the rim; a ball that rolls over the
    rim's edge into the hole has its centre above the rim for the first ~9 mm of the drop, and that drop ends
    the alignment, it is not the tool leaving the funnel.

    Attributes
    ----------
    contact : float or None
        Time of first contact (``|F_m| > ENGAGE_FORCE``), s.
    episodes : list of (float, float)
        ``(begin, end)`` s of every counted loss.
    """

    def __init__(self, clearance):
        self.clearance = float(clearance)
        self.contact = self._since = None
        self.episodes = []

    def update(self, t, force_norm, height):
        """One sample: time ``t`` (s), ``|F_m|`` (N), the TCP's height above the rim (m)."""
        if self.contact is None:
            if force_norm > ENGAGE_FORCE:
                self.contact = t
            return
        above = height > self.clearance
        if force_norm < LOSS_FORCE:
            if self._since is None and above:
                self._since = t
        elif self._since is not None:  # contact again: a loss if it was long and still above
            if above and t - self._since >= LOSS_TIME - 1e-9:
                self.episodes.append((self._since, t))
            self._since = None


@contextlib.contextmanager
def floating_trial(policy, friction, mass, offset, steps_per_command=2):
    """The setting of one trial on ``floating_funnel``: the world (table friction ``friction``, funnel
    ``mass`` kg) with the TCP ``offset`` (dx, dy, m) off the funnel axis at the world's start height, an
    executor core for ``policy`` and the lockstep sim core (the controller once every ``steps_per_command``
    physics steps of 1 ms). Yields ``(spec, sim, robot, core, lock)``; the world is closed on exit."""
    from lmc_control.executor_core import ExecutorCore
    from lmc_sim_bridge.physics import World
    from lmc_sim_bridge.sim_core import SimCore
    from lmc_sim_bridge.worlds import get_world

    spec = get_world("floating_funnel", mass=float(mass), table_friction=float(friction))
    axis = spec.geometry["hole_center"]
    start = np.array([axis[0] + offset[0], axis[1] + offset[1], spec.start.center[2]])
    with World(spec) as sim:
        robot = sim.robots[0]
        robot.reset(start, np.asarray(spec.start.quat_xyzw, float))
        core = ExecutorCore(policy, lockstep=True, max_force=80.0)
        lock = SimCore(sim, lockstep=True, steps_per_command=int(steps_per_command))
        yield spec, sim, robot, core, lock


def run_floating_trial(policy, friction, mass, offset, max_time=15.0, settle_time=0.3, steps_per_command=2):
    """One trial on ``floating_funnel`` (table friction ``friction``, funnel ``mass`` kg), the TCP starting
    ``offset`` (dx, dy, m) off the funnel axis at the world's start height; the controller runs once every
    ``steps_per_command`` physics steps of 1 ms (2: 500 Hz). Returns the result dict of the module doc."""
    from lmc.bench.trials import run_lockstep
    from lmc_msgs_py.rotations import yaw_of
    from lmc_sim_bridge.worlds.floating import goal_in_object

    with floating_trial(policy, friction, mass, offset, steps_per_command) as (spec, sim, robot, core, lock):
        p0, q0 = sim.object_pose()
        losses = ContactLossCounter(spec.tool.tip_to_surface)
        losses_centre = ContactLossCounter(0.0)

        def observe(k, s):
            f = float(np.linalg.norm(s.force_world))
            height = float(s.position_world[2] - sim.object_pose()[0][2])  # its origin: the hole centre at the rim
            losses.update(sim.t, f, height)
            losses_centre.update(sim.t, f, height)
        t0, done_at = run_lockstep(sim, robot, core, max_time=max_time, settle_time=settle_time, observe=observe,
                                   sim_core=lock)
        s = robot.state()
        p1, q1 = sim.object_pose()
        yaw = math.degrees(yaw_of(q1) - yaw_of(q0))
        yaw = (yaw + 180.0) % 360.0 - 180.0
        speed = float(np.linalg.norm(s.linear_velocity_world))
        ok = core.state in ("done", "running") and goal_in_object(spec, s.position_world, p1, yaw_of(q1), speed)
        return {"success": bool(ok), "contact_losses": len(losses.episodes),
                "contact_losses_centre_rule": len(losses_centre.episodes),
                "displacement_mm": round(1e3 * math.hypot(p1[0] - p0[0], p1[1] - p0[1]), 3),
                "yaw_change_deg": round(abs(yaw), 3),
                "peak_force": round(float(lock.channels[robot.index].peak_force), 3),
                "time": round(float((done_at or sim.t) - t0), 4),
                "first_contact": None if losses.contact is None else round(losses.contact - t0, 4),
                "loss_starts": [round(b - losses.contact, 4) for b, _ in losses.episodes],
                "reason": core.runner.current.reason if core.state == "done" else (core.last_fault or "timeout"),
                "start_offset_mm": [round(1e3 * v, 2) for v in offset]}


def _one(job):
    label, policy, friction, mass, offset, max_time, steps = job
    return label, run_floating_trial(policy, friction, mass, offset, max_time, steps_per_command=steps)


def summarize(results):
    """``{"success_rate", "ci95", ...medians...}`` of one method's trial results."""
    n = len(results)
    k = sum(r["success"] for r in results)
    out = rate_with_ci(k, n)

    def med(key):
        return round(float(np.median([r[key] for r in results])), 3) if results else None
    out.update({"successes": k, "trials": n,
                "trials_without_contact_loss": sum(r["contact_losses"] == 0 for r in results),
                "trials_without_contact_loss_centre_rule": sum(r.get("contact_losses_centre_rule", 0) == 0
                                                               for r in results),
                "median_displacement_mm": med("displacement_mm"), "median_yaw_change_deg": med("yaw_change_deg"),
                "median_peak_force": med("peak_force"), "median_time": med("time")})
    return out


def bench_low_gravity(policy, frictions=(0.3, 0.005), masses=(0.5, 2.0, 8.0), trials=10, seed=0, workers=1,
                      max_time=15.0, say=print, k_ri=None, gains=None, methods=METHODS, steps_per_command=2):
    """Every (friction, mass) condition, both methods, ``trials`` seeded start offsets each (the same offsets
    for both methods and every condition); the controllers run every ``steps_per_command`` ms.

    Returns
    -------
    result : dict
        ``{"conditions": [{"friction", "mass", "k_ri", "methods": {"impedance": {"success_rate", "ci95", ...,
        "results": [...]}, "low_gravity": {...}}}], "trials", "seed", "wall_time"}``.
    """
    from lmc.bench.trials import run_jobs

    offsets = start_offsets(trials, seed)
    jobs, meta = [], []
    for f in frictions:
        for m in masses:
            lg = low_gravity_policy(policy, m, k_ri, gains)
            meta.append((f, m, lg["phases"][0]["force_gains"]["k_ri"]))
            for method, pol in (("impedance", policy), ("low_gravity", lg)):
                if method not in methods:
                    continue
                for off in offsets:
                    jobs.append(((f, m, method), pol, f, m, off, max_time, steps_per_command))
    t0 = time.perf_counter()
    out = run_jobs(_one, jobs, workers, say, "low-gravity")
    conditions = []
    for f, m, kr in meta:
        by_method = {}
        for method in methods:
            res = out.get((f, m, method), [])
            by_method[method] = {**summarize(res), "results": res}
        conditions.append({"friction": f, "mass": m, "k_ri": round(kr, 4), "methods": by_method})
    return {"conditions": conditions, "trials": trials, "seed": seed,
            "low_gravity_gains": {**LOW_GRAVITY_GAINS, **(gains or {})},
            "loop_rate": 1000.0 / steps_per_command, "wall_time": round(time.perf_counter() - t0, 1)}


def format_table(result):
    """A plain-text table of the conditions (rates with their 95 % Wilson intervals, medians)."""
    lines = [f"{'friction':>8} {'mass':>5} {'method':>12} {'success':>16} {'no loss':>7} {'(centre)':>8} {'disp mm':>8} "
             f"{'yaw deg':>8} {'peak N':>7} {'time s':>7}"]
    for c in result["conditions"]:
        for method in c["methods"]:
            s = c["methods"][method]
            lo, hi = s["ci95"]
            lines.append(f"{c['friction']:>8g} {c['mass']:>5g} {method:>12} "
                         f"{s['successes']:>2}/{s['trials']:<2} [{lo:.2f},{hi:.2f}] "
                         f"{s['trials_without_contact_loss']:>4}/{s['trials']:<2} "
                         f"{s['trials_without_contact_loss_centre_rule']:>5}/{s['trials']:<2} {s['median_displacement_mm']:>8.2f} "
                         f"{s['median_yaw_change_deg']:>8.2f} {s['median_peak_force']:>7.2f} {s['median_time']:>7.2f}")
    return "\n".join(lines)


def plot_result(result, path):
    """Median displacement, contact losses and peak force per condition, both methods side by side."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    conds = result["conditions"]
    labels = [f"μ {c['friction']:g}\n{c['mass']:g} kg" for c in conds]
    x = np.arange(len(conds))
    fig, axes = plt.subplots(1, 5, figsize=(18, 3.8))
    panels = [("successes", "successes"), ("median_displacement_mm", "object displacement, mm (median, log)"),
              ("median_yaw_change_deg", "object yaw change, deg (median, log)"),
              ("median_peak_force", "peak force, N (median)"),
              ("trials_without_contact_loss", "trials without contact loss")]
    for ax, (key, title) in zip(axes, panels):
        for j, (method, color) in enumerate((("impedance", "tab:blue"), ("low_gravity", "tab:orange"))):
            if method not in conds[0]["methods"]:
                continue
            vals = [c["methods"][method][key] for c in conds]
            ax.bar(x + (j - 0.5) * 0.38, vals, 0.38, label=method, color=color)
        if "log" in title:  # millimetres next to hundreds of millimetres
            ax.set_yscale("log")
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=7)
        ax.set_title(title, fontsize=9)
    # above the panels: inside one it covers the bars that reach the top
    fig.legend(*axes[0].get_legend_handles_labels(), loc="upper left", ncol=2, fontsize=8, frameon=False)
    fig.suptitle(f"floating funnel, {result['trials']} trials per bar (lmc bench low-gravity)", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.94))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_json(result, path):
    Path(path).write_text(json.dumps(result, indent=1) + "\n")
    return Path(path)


def add_parser(bench_subparsers):
    """Add ``low-gravity`` to the ``lmc bench`` subparsers."""
    from lmc_msgs_py.json_output import add_json_option

    c = bench_subparsers.add_parser(
        "low-gravity", help="impedance (the learned funnel LMC) vs the low-gravity controller on a floating funnel",
        description="Learn the funnel LMC from demonstrations, then align the tool with a funnel that floats on "
                    "the table (world floating_funnel), with impedance control and with the low-gravity "
                    "controller (eq. 2.6) taking over at first contact, per table friction and funnel mass.")
    c.add_argument("--friction", default="0.3,0.005", help="funnel-table friction coefficients (default 0.3,0.005)")
    c.add_argument("--mass", default="0.5,2,8", help="funnel masses, kg (default 0.5,2,8)")
    c.add_argument("--trials", type=int, default=10, help="start offsets per condition and method (default 10)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--workers", type=int, default=1, help="parallel trials (default 1)")
    c.add_argument("--max-time", type=float, default=15.0, help="sim seconds per trial (default 15)")
    c.add_argument("--k-ri", type=float, default=None,
                   help=f"positive feedback gain (default {K_RI_FRACTION} of the rigid-contact bound per mass); "
                        "one at or beyond the bound is refused")
    c.add_argument("--gain", action="append", default=[], metavar="KEY=NUMBER",
                   help="override one low-gravity gain (repeatable), e.g. damping_orthogonal=40; defaults: "
                        + ", ".join(f"{k} {v:g}" for k, v in LOW_GRAVITY_GAINS.items()))
    c.add_argument("--loop-rate", type=float, default=500.0,
                   help="controller rate, Hz: 1000 / an integer (default 500; sets the low-gravity loop_rate too)")
    c.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated subset of {','.join(METHODS)} (default both)")
    c.add_argument("--learn-on", choices=LEARN_WORLDS, default=LEARN_WORLDS[0],
                   help="world of the teacher's demonstrations: floating_funnel (the floating funnel itself, "
                        "air off, 2 kg: as a person would teach it; default) or funnel (the static funnel)")
    c.add_argument("--bags", nargs="*", default=None, help="learn the funnel LMC from these bags instead of demos")
    add_json_option(c, "the results")
    c.add_argument("--plot", default=None, metavar="FILE.png", help="bar chart of the conditions")
    c.set_defaults(func=_cmd)
    return c


def _cmd(a):
    from lmc.bench.convergence import learn_for_bench
    from lmc_msgs_py.json_output import STDOUT, emit_json, human_stream

    frictions = parse_list(a.friction, "--friction", least=0.0)
    masses = parse_list(a.mass, "--mass", above=0.0)
    if a.trials < 1:
        raise ValueError(f"--trials: expected at least 1, got {a.trials}")
    if a.workers < 1:
        raise ValueError(f"--workers: expected at least 1, got {a.workers}")
    gains = parse_gains(a.gain)
    steps = steps_per_command_for(a.loop_rate)
    gains.setdefault("loop_rate", 1000.0 / steps)
    methods = [m.strip() for m in str(a.methods).split(",") if m.strip()]
    if not methods or any(m not in METHODS for m in methods):
        raise ValueError(f"--methods: expected a comma-separated subset of {','.join(METHODS)}, got {a.methods!r}")
    check_k_ri(a.k_ri, masses, gains)
    out = human_stream(a.json)
    say = (lambda s: print(s, file=out, flush=True))
    policy, _ = learn_for_bench(a.learn_on, seed=a.seed, bags=a.bags, n_demos=N_DEMOS, say=say)
    res = bench_low_gravity(policy, frictions, masses, trials=a.trials, seed=a.seed, workers=a.workers,
                            max_time=a.max_time, say=say, k_ri=a.k_ri, gains=gains,
                            methods=methods, steps_per_command=steps)
    res["learned_on"] = "bags" if a.bags else a.learn_on
    print(format_table(res), file=out)
    if a.json == STDOUT:
        emit_json(res, STDOUT, indent=1)
    elif a.json:
        write_json(res, a.json)
        print(f"wrote {a.json}", file=out)
    if a.plot:
        plot_result(res, a.plot)
        print(f"wrote {a.plot}", file=out)
    return 0
