"""A noise model for the simulated wrist F/T sensor: white noise plus a slowly drifting error, seeded.

Per sample and per axis ``i`` of the wrench (force N, torque N m, world frame, at the TCP):

    measured_i = true_i (1 + g_i(t)) + n_i,    n_i ~ N(0, sigma_i^2) white,
    g_i(t)     Ornstein-Uhlenbeck, stationary std ``drift``, correlation time ``drift_time``

``sigma`` is ``white_force`` (N) on the force axes and ``white_force * TORQUE_LEVER`` (N m) on the torque
axes. The drift is the part a calibration at reset does not remove (temperature, load): a relative error of
the load that wanders over seconds, so it biases a held contact force and vanishes in free space. A preset
is written ``"<white> N + <drift> %"``, e.g. :data:`PRESETS` ``"1N+4%"``. Off by default (no model).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

TORQUE_LEVER = 0.05  # m: the torque noise is the force noise at this lever (a wrist sensor's tool scale)

PRESETS = {"off": None, "1N+4%": (1.0, 0.04)}
"""Named presets: ``(white_force N, drift fraction)``; ``off`` = no noise."""

_PATTERN = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e-?[0-9]+)?)\s*N\s*\+\s*([0-9]*\.?[0-9]+)\s*%\s*$", re.I)


@dataclass(frozen=True)
class NoiseSpec:
    """Parameters of :class:`FTNoise`: ``white_force`` N (std per force axis), ``drift`` (std of the relative
    error, fraction), ``drift_time`` s (its correlation time), ``seed``."""

    white_force: float = 1.0
    drift: float = 0.04
    drift_time: float = 1.0
    seed: int = 0

    def __post_init__(self):
        for name, v in (("white_force", self.white_force), ("drift", self.drift)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 1000):
                raise ValueError(f"ft_noise.{name}: expected a finite number in [0, 1000], got {v!r}")
        if not (isinstance(self.drift_time, (int, float)) and math.isfinite(self.drift_time)
                and self.drift_time > 0):
            raise ValueError(f"ft_noise.drift_time: expected a number > 0 (s), got {self.drift_time!r}")


def parse_noise(text, seed=0, drift_time=1.0):
    """The noise a preset string names: None for ``""``/``"off"``, else a :class:`NoiseSpec`.

    Parameters
    ----------
    text : str
        A key of :data:`PRESETS` or ``"<white> N + <drift> %"`` (spaces optional), e.g. ``"0.5N+2%"``.
    seed : int
        Seed of the noise generator.

    Raises
    ------
    ValueError
        Neither form; the message shows the expected one.
    """
    key = str(text).strip()
    if key in ("", "off"):
        return None
    m = _PATTERN.match(key)
    if m is None:
        raise ValueError(f"ft_noise: expected 'off' or '<white> N + <drift> %' (e.g. '1N+4%'), got {text!r}")
    return NoiseSpec(white_force=float(m.group(1)), drift=float(m.group(2)) / 100.0, drift_time=drift_time,
                     seed=int(seed))


def ou_step(g, dt, std, tau, xi):
    """One exact step of an Ornstein-Uhlenbeck process.

    Parameters
    ----------
    g : array, shape (n,)
        Current values.
    dt, tau : float
        Step and correlation time, s.
    std : float
        Stationary standard deviation.
    xi : array, shape (n,)
        Standard normal draws.

    Returns
    -------
    g : array, shape (n,)
    """
    a = math.exp(-dt / tau)
    return a * g + std * math.sqrt(1.0 - a * a) * xi


class FTNoise:
    """The model of the module doc for one sensor: :meth:`apply` to every published sample."""

    def __init__(self, spec: NoiseSpec):
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        self.sigma = np.array([spec.white_force] * 3 + [spec.white_force * TORQUE_LEVER] * 3)
        self.reset()

    def reset(self):
        """A new drift state, drawn from its stationary distribution (the next sample starts it)."""
        self.g = self.spec.drift * self.rng.standard_normal(6)
        self.t_last = None

    def apply(self, wrench6, t):
        """The measured wrench (array, shape (6,)) for the true one (N, N m) at sim time ``t`` (s)."""
        if self.t_last is not None and t > self.t_last:
            self.g = ou_step(self.g, t - self.t_last, self.spec.drift, self.spec.drift_time,
                             self.rng.standard_normal(6))
        self.t_last = t
        w = np.asarray(wrench6, float)
        return w * (1.0 + self.g) + self.sigma * self.rng.standard_normal(6)
