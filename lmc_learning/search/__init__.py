"""Learned search for holes without a chamfer (thesis ch. 5, METHODS §4): TSHIX and its baselines.

The pipeline, each step a pure function in its own module:

1. **Search frame** (:mod:`.frame`, :func:`search_frame_points`): every demonstration is expressed relative
   to its own *start* (the first sample in contact with the surface while searching), not to the goal,
   because the goal is what the executor does not know. Axes stay parallel to the world axes; in the 3-D
   variant the third coordinate is the tool's yaw about world z relative to its yaw at the start.
2. **Search points** (:func:`search_mask`): samples pressed onto the surface (normal force above a
   threshold) and not yet dropped into the hole (height within ``drop_depth`` of the contact height).
   They are thinned by arc length (:func:`thin_by_arclength`) so that dwelling does not weigh more than
   moving.
3. **Exploration distribution** (:mod:`.gmm`, :func:`fit_exploration_distribution`): a Gaussian, or a
   Gaussian mixture fitted by EM (:func:`gmm_fit`) where BIC prefers it. The points are trajectory samples
   and strongly autocorrelated, so BIC uses an *effective* sample count (:func:`effective_sample_size`) and
   the log-likelihood scaled to it; with the raw count every wandering path looks multimodal.
4. **TSHIX** (:mod:`.tsp`, :func:`plan_tshix`): ``n_samples`` draws from the distribution, an open TSP path
   from the start through all of them (LKH via ``elkai``; nearest neighbour + 2-opt if it raises),
   resampled by arc length and smoothed with a Savitzky-Golay filter.
5. **Pose-invariant dynamics** (:mod:`.dynamics`, :class:`PoseInvariantDynamics`, eq. 5.3): a joint
   Gaussian ``N(Δs, a | μ, Σ)`` of the state change over ``dt`` and the teacher's wrench ``a = [-F, -T]``
   (``F``, ``T`` = what the environment applies to the tool); conditioning on the planned ``Δs``
   (:func:`condition_gaussian`) gives the feed-forward ``F_f, T_f`` for the impedance law (eq. 2.3).

Baselines sharing the planner interface ``plan_x(distribution_or_region, start_xy, rng, **params) ->
waypoints (m, d)`` in the world frame (dispatch by name: :mod:`.planners`, :func:`plan`): ergodic coverage
(:mod:`.ergodic`, :func:`plan_ergodic`, spectral multiscale coverage feedback law of Mathew & Mezić 2011 at
a bounded speed), Archimedean spiral (:mod:`.baselines`, :func:`plan_spiral`, 2-D) and a random walk
(:func:`plan_random_walk`). :func:`time_parametrize` and :func:`sample_path` (:mod:`.timing`) turn any of
them into a timed path at the same speed limits. :mod:`.yaw` holds the yaw stage of the staged 3-D search;
:mod:`.estimator` the sklearn-like :class:`SearchLearner` that ties it together.

Not imported here: :mod:`.synthetic` (synthetic blindfolded demonstrations) and :mod:`.plots` (matplotlib).

Conventions: ``d`` is 2 (state ``(x, y)``, m) or 3 (``(x, y, yaw)``, m, m, rad). "Search frame" =
world axes, origin at the start (and yaw relative to the start yaw). Quaternions are ``(x, y, z, w)``.
No rclpy here.
"""
from lmc_msgs_py.rotations import tool_yaw

from .baselines import archimedean_spiral, plan_random_walk, plan_spiral
from .dynamics import (WRENCH_NAMES, PoseInvariantDynamics, condition_gaussian, dynamics_pairs,
                       feedforward_along)
from .ergodic import (FourierDomain, distribution_coefficients, ergodic_domain, ergodic_metric, plan_ergodic,
                      sobolev_weights)
from .estimator import SearchLearner
from .frame import (STATE_NAMES, demo_states, effective_sample_size, search_frame_points, search_mask,
                    thin_by_arclength)
from .gmm import (SearchDistribution, SearchRegion, fit_exploration_distribution, gaussian_logpdf, gmm_fit,
                  gmm_logpdf, gmm_n_parameters)
from .planners import METHODS, PLANNERS, plan
from .timing import (DEFAULT_SPEED, DEFAULT_YAW_SPEED, check_in_workspace, path_length, sample_path,
                     time_parametrize)
from .tsp import (distance_matrix, lkh_tour, nearest_neighbour_2opt, open_path_length, plan_tshix,
                  resample_polyline, savgol_smooth_path, tsp_open_path)
from .yaw import rotation_prior, yaw_sweep

__all__ = [
    # constants
    "DEFAULT_SPEED", "DEFAULT_YAW_SPEED", "METHODS", "PLANNERS", "STATE_NAMES", "WRENCH_NAMES",
    # search frame and points
    "demo_states", "effective_sample_size", "search_frame_points", "search_mask", "thin_by_arclength",
    "tool_yaw",
    # exploration distribution
    "SearchDistribution", "SearchRegion", "fit_exploration_distribution", "gaussian_logpdf", "gmm_fit",
    "gmm_logpdf", "gmm_n_parameters",
    # timing and workspace
    "check_in_workspace", "path_length", "sample_path", "time_parametrize",
    # TSHIX
    "distance_matrix", "lkh_tour", "nearest_neighbour_2opt", "open_path_length", "plan_tshix",
    "resample_polyline", "savgol_smooth_path", "tsp_open_path",
    # ergodic coverage
    "FourierDomain", "distribution_coefficients", "ergodic_domain", "ergodic_metric", "plan_ergodic",
    "sobolev_weights",
    # spiral, random walk, dispatch, yaw stage
    "archimedean_spiral", "plan", "plan_random_walk", "plan_spiral", "rotation_prior", "yaw_sweep",
    # dynamics and the estimator
    "PoseInvariantDynamics", "SearchLearner", "condition_gaussian", "dynamics_pairs", "feedforward_along",
]
