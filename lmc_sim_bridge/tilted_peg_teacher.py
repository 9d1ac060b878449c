"""The single-arm demonstrations of the dual-arm chapter (thesis §7.3): a peg pushed into the ``peg_hole`` world's
hole from a start tilted by +-``tilt_deg`` about world y.

The kinesthetic :class:`~lmc_sim_bridge.teacher.Teacher` of ``peg_hole`` does the pushing (a loose grip at the
tip: from the first contact on the chamfer and the walls turn the peg upright); this teacher only fixes the
start: demonstration ``i`` is tilted by ``+tilt_deg`` (even ``i``) or ``-tilt_deg`` (odd ``i``) about world +y,
its tip 0.5-2.5 mm off the hole axis along world x (the plane of the tilt, where a hand that tilts the peg
about y leaves it), on the side the tilt leans to or the other (seeded). What the learner makes of two such
demonstrations is measured, not assumed (``lmc bench dual-arm --learn``).
"""
from __future__ import annotations

import math

import numpy as np

from lmc_sim_bridge.teacher import Teacher
from lmc_sim_bridge.teaching import run_demo

TILT_DEG = 8.0
"""Start tilt of the demonstrations, deg (the thesis' 8 deg)."""


class TiltedPegTeacher(Teacher):
    """:class:`~lmc_sim_bridge.teacher.Teacher` of ``peg_hole`` with the start tilt about world y fixed to
    ``+-tilt_deg`` (sign by ``demo_index`` parity) and the lateral start offset along world x."""

    def __init__(self, spec, demo_index, rng, *, tilt_deg=TILT_DEG, **params):
        self._fixed_tilt = math.radians(float(tilt_deg))
        super().__init__(spec, demo_index, rng, **params)

    def _setup_peg_hole(self):
        start, R_goal = super()._setup_peg_hole()
        g = self.geometry
        c = np.array(g["hole_center"], float)
        axis = np.array(g["hole_axis"], float)
        height = float((start - c) @ -axis)  # keep the drawn height above the hole
        side = 1.0 if self.rng.uniform() < 0.5 else -1.0
        lat = side * self.rng.uniform(0.5e-3, 2.5e-3)
        start = c - axis * height + np.array([lat, 0.0, 0.0])
        sign = 1.0 if self.demo_index % 2 == 0 else -1.0
        # rotation vector along +-y: _start_tilt is (angle, azimuth of the horizontal tilt axis)
        self._start_tilt = (self._fixed_tilt, 0.5 * math.pi if sign > 0 else -0.5 * math.pi)
        self.intents = [(c - start) / np.linalg.norm(c - start), axis]
        self._peg_start = start
        return start, R_goal


def tilted_peg_demo(demo_index, seed, max_time=15.0, tilt_deg=TILT_DEG):
    """One demonstration in ``peg_hole`` by :class:`TiltedPegTeacher` (no ROS; a
    :class:`~lmc_msgs_py.demo.Demo`, see :func:`lmc_sim_bridge.teaching.run_demo`)."""
    def make(spec, index, rng, **params):
        return TiltedPegTeacher(spec, index, rng, tilt_deg=tilt_deg, **params)
    return run_demo(make, "peg_hole", demo_index, seed, max_time=max_time)
