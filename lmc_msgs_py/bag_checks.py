"""What a demonstration bag must satisfy before it is learned from: time order and physical plausibility.

The rule for time (documented in ``docs/BAGS.md`` too), per stamped topic, messages in the order the bag
reader returns them (log time):

- a header stamp must be later than the one before it;
- a message repeated with the same stamp and the same values (sent twice) is dropped and counted;
- a stamp that goes backwards, or one repeated with different values (a frozen clock), refuses the bag:
  no sorting or dropping could say which of the samples is right, and sorting would silently double the
  speed of a stretch.

Plausibility: a bag that holds a number no arm and no sensor produces is a corrupted or mis-scaled
recording, refused with the topic, sample index and time of the first such sample. The bounds in
:data:`PLAUSIBLE` are an order of magnitude or more beyond a 7-axis arm's capabilities and a wrist sensor's
range, so they never refuse a real recording.
"""
from __future__ import annotations

import numpy as np

NS = 1_000_000_000

PLAUSIBLE = {
    "force_N": 1e4,  # |F| of a wrist force/torque sensor sample
    "torque_Nm": 1e3,  # |T|
    "position_m": 100.0,  # |p| of the TCP from the world origin
    "quat_norm_tol": 0.1,  # | |q| - 1 | of a pose's quaternion (it is normalised after the check)
    "speed_m_s": 10.0,  # TCP speed between two consecutive poses ...
    "jump_m": 0.01,  # ... when they are also more than this far apart (pose noise at 1 kHz is not a jump)
}
"""Bounds of physically plausible samples (see the module docstring)."""


class SampleError(ValueError):
    """A sample that breaks the time rule or a plausibility bound; the message names it (without the bag)."""


def _at(topic, i, stamps_ns):
    return f"{topic} sample {i} (t = {(int(stamps_ns[i]) - int(stamps_ns[0])) / NS:.4f} s)"


def check_time_order(stamps_ns, values, topic):
    """Apply the time rule to one topic.

    Parameters
    ----------
    stamps_ns : array of int64, shape (n,)
        Header stamps in reader order, ns.
    values : array, shape (n, k)
        The samples' values.
    topic : str
        For the message.

    Returns
    -------
    stamps_ns : array, shape (m,)
    values : array, shape (m, k)
        Without the repeated messages; strictly increasing stamps.
    n_repeated : int
        Messages dropped as repeats.

    Raises
    ------
    SampleError
        Stamps going backwards or a frozen clock, naming the first offending sample.
    """
    st = np.asarray(stamps_ns, dtype=np.int64)
    vals = np.asarray(values, dtype=float)
    if len(st) < 2:
        return st, vals, 0
    d = np.diff(st)
    back = np.flatnonzero(d < 0)
    if back.size:
        i = int(back[0]) + 1
        raise SampleError(f"{_at(topic, i, st)}: its stamp is {(st[i - 1] - st[i]) / NS:.6f} s earlier than the "
                          f"one before it; stamps must increase (time went backwards), so the bag is refused")
    same = np.flatnonzero(d == 0)
    if not same.size:
        return st, vals, 0
    frozen = same[np.any(vals[same + 1] != vals[same], axis=1)]
    if frozen.size:
        i = int(frozen[0]) + 1
        raise SampleError(f"{_at(topic, i, st)}: same stamp as the sample before it but other values (a frozen "
                          f"clock); stamps must increase, so the bag is refused")
    keep = np.ones(len(st), dtype=bool)
    keep[same + 1] = False
    return st[keep], vals[keep], int(same.size)


def _first(mask):
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _norms(a):
    """Row norms; a huge finite value gives inf (beyond every bound) without numpy's overflow warning."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.linalg.norm(a, axis=1)


def check_pose_samples(stamps_ns, pose, topic, bounds=PLAUSIBLE):
    """Refuse implausible poses: far from the origin, a quaternion far from unit, a jump.

    Parameters
    ----------
    stamps_ns : array of int64, shape (n,)
        Strictly increasing, ns.
    pose : array, shape (n, 7)
        Position (m) then quaternion (x, y, z, w), world frame.
    """
    p, q = pose[:, :3], pose[:, 3:7]
    r = _norms(p)
    i = _first(r > bounds["position_m"])
    if i is not None:
        raise SampleError(f"{_at(topic, i, stamps_ns)}: the TCP is {r[i]:.4g} m from the world origin, beyond the "
                          f"plausible {bounds['position_m']:g} m")
    qn = _norms(q)
    i = _first(np.abs(qn - 1.0) > bounds["quat_norm_tol"])
    if i is not None:
        raise SampleError(f"{_at(topic, i, stamps_ns)}: the orientation quaternion has norm {qn[i]:.4g}, expected "
                          f"1 within {bounds['quat_norm_tol']:g}")
    if len(p) > 1:
        with np.errstate(over="ignore", invalid="ignore"):
            step = _norms(np.diff(p, axis=0))
            speed = step / (np.diff(stamps_ns) / NS)
        i = _first((speed > bounds["speed_m_s"]) & (step > bounds["jump_m"]))
        if i is not None:
            raise SampleError(f"{_at(topic, i + 1, stamps_ns)}: the TCP jumped {step[i]:.4g} m since the sample "
                              f"before, {speed[i]:.4g} m/s, beyond the plausible {bounds['speed_m_s']:g} m/s")


def check_wrench_samples(stamps_ns, wrench, topic, bounds=PLAUSIBLE):
    """Refuse implausible wrenches.

    Parameters
    ----------
    stamps_ns : array of int64, shape (n,)
    wrench : array, shape (n, 6)
        Force (N) then torque (N m).
    """
    for cols, key, unit, what in ((slice(0, 3), "force_N", "N", "|F|"), (slice(3, 6), "torque_Nm", "N m", "|T|")):
        mag = _norms(wrench[:, cols])
        i = _first(mag > bounds[key])
        if i is not None:
            raise SampleError(f"{_at(topic, i, stamps_ns)}: {what} = {mag[i]:.4g} {unit}, beyond the plausible "
                              f"{bounds[key]:g} {unit} of a wrist force/torque sensor")
