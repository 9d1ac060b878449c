"""From a :class:`~lmc_msgs_py.demo.Demo` to what the LMC learner needs, as pure functions.

* NaN samples dropped and counted (:func:`drop_nan`);
* linear velocity by a Savitzky-Golay smoothing differentiator (:func:`savgol_velocity`), angular velocity
  from quaternions the same way (:func:`angular_velocity_from_quat`), both on a uniform time grid so that
  jitter and gaps from dropped samples do not bias the derivative;
* every sample labelled free (moving, no contact), contact (moving, in contact) or stationary, and the
  samples next to contact transitions (impact spikes, velocity blended across the kink) excluded
  (:func:`classify_samples`, :func:`transition_mask`);
* :func:`prepare_demo` runs all of it for one demonstration.

All vectors are in the world frame, SI units; ``quat_xyzw`` maps TCP to world coordinates (x, y, z, w).
Nothing here imports rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from lmc_msgs_py.rotations import continuous_quaternions, quat_conjugate, quat_multiply

FREE, CONTACT, STATIONARY = 0, 1, 2
LABEL_NAMES = {FREE: "free", CONTACT: "contact", STATIONARY: "stationary"}


class LearningError(ValueError):
    """Learning cannot proceed; the message says why in words a user understands."""


class DemoError(LearningError):
    """One demonstration is unusable (no motion, too short, wrong frame ...); the message names it."""


# ------------------------------------------------------------------------------------------ cleaning
def drop_nan(t, *arrays):
    """Drop every sample in which any value is not finite.

    Parameters
    ----------
    t : array, shape (n,)
        Sample times, s.
    *arrays : arrays, shape (n, k)
        Per-sample values (positions, quaternions, wrenches ...).

    Returns
    -------
    keep : array of bool, shape (n,)
        True for the samples kept.
    n_dropped : int
    """
    t = np.asarray(t, dtype=float)
    keep = np.isfinite(t)
    for a in arrays:
        a = np.asarray(a, dtype=float)
        keep &= np.all(np.isfinite(a.reshape(len(t), -1)), axis=1)
    return keep, int(np.count_nonzero(~keep))


# -------------------------------------------------------------------------------------- derivatives
def _uniform_grid(t):
    dt = float(np.median(np.diff(t)))
    n = int(round((t[-1] - t[0]) / dt)) + 1
    return t[0] + dt * np.arange(n), dt


def _window_samples(window_s, dt, polyorder, n):
    w = int(round(window_s / dt)) | 1  # odd
    w = max(w, polyorder + 2 + (polyorder + 2 + 1) % 2)
    if w > n:
        w = n if n % 2 else n - 1
    return w


def savgol_velocity(t, x, window_s=0.1, polyorder=2):
    """Smoothed values and their time derivative by a Savitzky-Golay filter.

    The samples are linearly interpolated to a uniform grid at the median sample period, filtered there
    and interpolated back, so irregular stamps and gaps (dropped samples) do not bias the derivative.

    Parameters
    ----------
    t : array, shape (n,)
        Strictly increasing sample times, s.
    x : array, shape (n, k)
        Values (e.g. TCP position, world frame, m).
    window_s : float
        Filter window, s (rounded to an odd number of samples). Default 0.1 s: 51 samples at 500 Hz,
        which takes 0.05 mm position noise to about 0.3 mm/s velocity noise.
    polyorder : int
        Local polynomial order.

    Returns
    -------
    x_smooth : array, shape (n, k)
    xdot : array, shape (n, k)
        Units of ``x`` per second.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    one_d = x.ndim == 1
    if one_d:
        x = x[:, None]
    tg, dt = _uniform_grid(t)
    xg = np.column_stack([np.interp(tg, t, x[:, j]) for j in range(x.shape[1])])
    w = _window_samples(window_s, dt, polyorder, len(tg))
    if w <= polyorder:
        xs, xd = xg, np.gradient(xg, dt, axis=0)
    else:
        xs = savgol_filter(xg, w, polyorder, deriv=0, axis=0, mode="interp")
        xd = savgol_filter(xg, w, polyorder, deriv=1, delta=dt, axis=0, mode="interp")
    xs = np.column_stack([np.interp(t, tg, xs[:, j]) for j in range(x.shape[1])])
    xd = np.column_stack([np.interp(t, tg, xd[:, j]) for j in range(x.shape[1])])
    return (xs[:, 0], xd[:, 0]) if one_d else (xs, xd)


def angular_velocity_from_quat(t, quat_xyzw, window_s=0.1, polyorder=2):
    """Angular velocity in the world frame from TCP orientations.

    With ``q`` mapping TCP to world coordinates, ``dq/dt = 1/2 [omega, 0] * q``, so
    ``omega = 2 vec(dq/dt * conj(q))``; ``dq/dt`` by :func:`savgol_velocity` on sign-continuous
    quaternions.

    Parameters
    ----------
    t : array, shape (n,)
        Sample times, s.
    quat_xyzw : array, shape (n, 4)
        TCP orientation, (x, y, z, w) order, maps TCP to world.

    Returns
    -------
    omega_world : array, shape (n, 3)
        rad/s, world frame.
    """
    q = continuous_quaternions(quat_xyzw)
    qs, qd = savgol_velocity(t, q, window_s, polyorder)
    qs = qs / np.linalg.norm(qs, axis=1, keepdims=True)
    return 2.0 * quat_multiply(qd, quat_conjugate(qs))[:, :3]


# ----------------------------------------------------------------------------------- classification
def classify_samples(motion, wrench_part, speed_threshold, contact_threshold):
    """Label each sample free, contact or stationary.

    Parameters
    ----------
    motion : array, shape (n, 3)
        Velocity (m/s) or angular velocity (rad/s), world frame.
    wrench_part : array, shape (n, 3)
        Measured force (N) or torque (N m) the environment applies to the tool, world frame.
    speed_threshold : float
        Below this speed a sample is :data:`STATIONARY`.
    contact_threshold : float
        Above this force/torque magnitude a moving sample is :data:`CONTACT`, else :data:`FREE`.

    Returns
    -------
    labels : array of int, shape (n,)
    """
    speed = np.linalg.norm(motion, axis=1)
    mag = np.linalg.norm(wrench_part, axis=1)
    labels = np.where(mag > contact_threshold, CONTACT, FREE)
    return np.where(speed < speed_threshold, STATIONARY, labels)


def transition_mask(t, in_contact, before_s=0.05, after_s=0.02):
    """Samples to exclude around contact transitions.

    After each no-contact -> contact onset the force spikes (impact) for about 20 ms; on both sides of a
    transition the smoothed velocity blends the directions before and after the kink.

    Parameters
    ----------
    t : array, shape (n,)
        Sample times, s.
    in_contact : array of bool, shape (n,)
    before_s : float
        Excluded time before each transition, s (half the smoothing window by default).
    after_s : float
        Excluded time after each onset (impact) or release, s.

    Returns
    -------
    exclude : array of bool, shape (n,)
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(in_contact, dtype=bool)
    exclude = np.zeros(len(t), dtype=bool)
    edges = np.flatnonzero(c[1:] != c[:-1]) + 1
    for k in edges:
        after = after_s if c[k] else max(after_s, before_s)  # onset: impact spike; release: blending
        exclude |= (t >= t[k] - before_s) & (t <= t[k] + after)
    return exclude


# ------------------------------------------------------------------------------------- one demo
@dataclass
class PreparedDemo:
    """One demonstration ready for learning (all arrays have ``n`` rows, world frame, SI units).

    Attributes
    ----------
    index, name : int, str
        Position in the list given to the learner, and the demo's name.
    t : (n,) s.     position : (n, 3) m, smoothed.     velocity : (n, 3) m/s.
    omega : (n, 3) rad/s.     force : (n, 3) N.     torque : (n, 3) N m (both lightly smoothed).
    labels_trans, labels_rot : (n,) int
        :data:`FREE` / :data:`CONTACT` / :data:`STATIONARY` for translation and rotation.
    exclude_trans, exclude_rot : (n,) bool
        Samples left out of learning: next to contact transitions (impact spikes, velocity blended across
        the kink) and next to starts and stops of the motion (SG velocity there is small and its direction
        is mostly noise).
    dt : (n,) s
        Time each sample stands for (for work and mean speeds).
    n_dropped_nan : int
    """

    index: int
    name: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    labels_trans: np.ndarray
    labels_rot: np.ndarray
    exclude_trans: np.ndarray
    exclude_rot: np.ndarray
    dt: np.ndarray
    n_dropped_nan: int = 0
    intent: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.t)


def prepare_demo(demo, index=0, *, window_s=0.1, polyorder=2, force_window_s=0.03, speed_threshold=0.003,
                 rot_speed_threshold=0.05, force_threshold=1.5, torque_threshold=0.1, impact_skip_s=0.02):
    """Clean, differentiate and label one demonstration.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
        World frame (``demo.meta["frame"]``, when present, must be ``"world"``).
    index : int
        Its position in the learner's list, for messages.
    window_s, polyorder : float, int
        Savitzky-Golay window (s) and order for velocities.
    force_window_s : float
        Savitzky-Golay window (s) for the light smoothing of force and torque.
    speed_threshold, rot_speed_threshold : float
        m/s and rad/s below which a sample is stationary.
    force_threshold, torque_threshold : float
        N and N m above which a moving sample is in contact.
    impact_skip_s : float
        Time after each contact onset left out (impact spike), s.

    Returns
    -------
    PreparedDemo

    Raises
    ------
    DemoError
        Wrong frame, too few valid samples, non-increasing time, degenerate quaternions.
    """
    label = f"demonstration {index} ({demo.name!r})" if demo.name else f"demonstration {index}"
    frame = (demo.meta or {}).get("frame", "world")
    if frame != "world":
        raise DemoError(f"{label}: frame {frame!r}, expected 'world' (poses and wrenches must be in the world frame)")
    keep, n_nan = drop_nan(demo.t, demo.position_world, demo.quat_xyzw, demo.force_world, demo.torque_world)
    t = demo.t[keep]
    if len(t) < 10:
        raise DemoError(f"{label} has too few valid samples ({len(t)} after dropping {n_nan} NaN samples)")
    if np.any(np.diff(t) <= 0):
        raise DemoError(f"{label}: time stamps are not strictly increasing")
    qn = np.linalg.norm(demo.quat_xyzw[keep], axis=1)
    if np.any(qn < 1e-6):
        raise DemoError(f"{label}: zero-length quaternion at sample {int(np.argmin(qn))}")
    x, v = savgol_velocity(t, demo.position_world[keep], window_s, polyorder)
    omega = angular_velocity_from_quat(t, demo.quat_xyzw[keep], window_s, polyorder)
    f, _ = savgol_velocity(t, demo.force_world[keep], force_window_s, polyorder)
    tq, _ = savgol_velocity(t, demo.torque_world[keep], force_window_s, polyorder)
    lt = classify_samples(v, f, speed_threshold, force_threshold)
    lr = classify_samples(omega, tq, rot_speed_threshold, torque_threshold)
    in_contact = np.linalg.norm(f, axis=1) > force_threshold
    exclude = transition_mask(t, in_contact, before_s=window_s / 2, after_s=impact_skip_s)
    ex_t = exclude | transition_mask(t, lt != STATIONARY, before_s=window_s / 2, after_s=window_s / 2)
    ex_r = exclude | transition_mask(t, lr != STATIONARY, before_s=window_s / 2, after_s=window_s / 2)
    dt = np.gradient(t)
    intent = None if demo.intent_world is None else np.asarray(demo.intent_world, dtype=float)[keep]
    meta = dict(demo.meta or {})
    meta["n_samples_total"] = int(len(demo.t))
    return PreparedDemo(index=index, name=demo.name, t=t, position=x, velocity=v, omega=omega, force=f,
                        torque=tq, labels_trans=lt, labels_rot=lr, exclude_trans=ex_t, exclude_rot=ex_r, dt=dt, n_dropped_nan=n_nan,
                        intent=intent, meta=meta)
