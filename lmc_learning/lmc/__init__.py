"""Linear Motion with Compliance (LMC) learned from pose + wrench demonstrations (thesis ch. 4, METHODS §3).

Each step of the flow is a pure function, tested on its own:

1. :func:`pitch` -- mean translational speed / mean rotational speed.
2. :func:`virtual_work`, :func:`three_dof_test` -- did the environment or the teacher move the tool?
3. :func:`sector_bounding_vectors` (sectors widened to pyramids, in and out of plane),
   :func:`projection_basis`, :func:`project_to_disc` (orthographic, along the normalised mean direction),
   :func:`quads_to_halfplanes`, :func:`vote_on_grid` (each demonstration weighted equally),
   :func:`chebyshev_center` (LP, ``scipy.optimize.linprog``), :func:`lift_from_disc`; all of it in
   :func:`desired_direction_by_sectors`, whose inlier fraction decides "no desired direction".
4. :func:`mean_motion_directions`, :func:`compliant_axes_bic` -- PCA + BIC for the compliant axes.
5. :func:`stiffness_damping` -- symmetric PSD, zero on compliant axes, critically damped elsewhere.
6. :func:`axis_count_posterior`, :func:`direction_cone`, :func:`choose_count`, :func:`suggest_start` -- how
   sure: a probability per compliant-axis count, 95 % cones, the decision rule (``when_unsure``) and the next
   demonstration to ask for.

:func:`learn_motion` runs 2-5 for one of translation (``v``, ``F_m``) or rotation (``omega``, ``T_m``);
:class:`LMCLearner` is the scikit-learn-like estimator on top. All vectors are in the world frame.
Nothing here imports rclpy.

Modules (everything public is re-exported here):

* :mod:`~lmc_learning.lmc.steps` -- steps 1, 2, 4, 5;
* :mod:`~lmc_learning.lmc.geometry` -- step 3, the sector / half-plane / LP geometry on the projection disc;
* :mod:`~lmc_learning.lmc.confidence` -- step 6;
* :mod:`~lmc_learning.lmc.learner` -- :func:`learn_motion`, :class:`MotionLMC` and :class:`LMCLearner`.
"""
from __future__ import annotations

from lmc_learning.lmc.confidence import (DIRECTION_CONE_SCALE, SIGMA_RANGE, AxisCountPosterior, axis_count_posterior,
                                         credible_counts, direction_cone, mean_direction_covariance, suggest_start,
                                         three_dof_probability)
from lmc_learning.lmc.geometry import (SectorVote, any_perpendicular, chebyshev_center, desired_direction_by_sectors,
                                       disc_polygon, lift_from_disc, points_in_polygons, polygon_vertices,
                                       project_to_disc, projection_basis, quads_to_halfplanes,
                                       sector_bounding_vectors, unit, vote_on_grid, weighted_votes)
from lmc_learning.lmc.learner import (AXIS_NAMES, WHEN_UNSURE, LMCLearner, MotionLMC, choose_count, confidence_dict,
                                      describe_direction, learn_motion, part_moved, vote_weights)
from lmc_learning.lmc.steps import (CompliantFit, bic_parameter_count, compliant_axes_bic, fit_psi_along,
                                    mean_motion_directions, pitch, stiffness_damping, three_dof_test,
                                    virtual_work)
from lmc_learning.preprocess import DemoError, LearningError

__all__ = ["LMCLearner", "MotionLMC", "SectorVote", "DemoError", "LearningError", "pitch", "virtual_work",
           "three_dof_test", "sector_bounding_vectors", "projection_basis", "project_to_disc", "lift_from_disc",
           "quads_to_halfplanes", "points_in_polygons", "vote_on_grid", "chebyshev_center", "polygon_vertices",
           "desired_direction_by_sectors", "mean_motion_directions", "compliant_axes_bic", "stiffness_damping",
           "learn_motion", "bic_parameter_count", "vote_weights", "weighted_votes", "disc_polygon",
           "CompliantFit", "fit_psi_along", "part_moved", "describe_direction", "AXIS_NAMES", "unit",
           "any_perpendicular", "WHEN_UNSURE", "choose_count", "confidence_dict", "DIRECTION_CONE_SCALE",
           "SIGMA_RANGE", "AxisCountPosterior", "axis_count_posterior", "credible_counts", "direction_cone",
           "mean_direction_covariance", "suggest_start", "three_dof_probability"]
