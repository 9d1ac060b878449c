"""The LMC learner: steps 2-5 for translation or rotation (:func:`learn_motion`) and the estimator on top.

:class:`LMCLearner` prepares every demonstration (:func:`lmc_learning.preprocess.prepare_demo`), concatenates
them and runs :func:`learn_motion` for translation (``v``, ``F_m``) and rotation (``omega``, ``T_m``);
the result is one phase of an ``lmc-policy/1`` file. All vectors are in the world frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lmc_learning.lmc.confidence import (AxisCountPosterior, axis_count_posterior, credible_counts, direction_cone,
                                         mean_direction_covariance, suggest_start, three_dof_probability)
from lmc_learning.lmc.geometry import SectorVote, desired_direction_by_sectors, unit
from lmc_learning.lmc.steps import (compliant_axes_bic, fit_psi_along, mean_motion_directions, pitch,
                                    stiffness_damping, three_dof_test, virtual_work)
from lmc_learning.preprocess import CONTACT, FREE, STATIONARY, DemoError, LearningError, prepare_demo
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.policy import new_policy

__all__ = ["AXIS_NAMES", "WHEN_UNSURE", "MotionLMC", "vote_weights", "part_moved", "learn_motion", "LMCLearner",
           "describe_direction", "choose_count", "confidence_dict"]

AXIS_NAMES = ("x", "y", "z")
WHEN_UNSURE = ("stiff", "compliant", "likely", "bic", "fail")
"""What to write when the compliant-axis count is undetermined: the fewest (``stiff``, default: a stiff axis
that should have been compliant pushes against the environment with a bounded force, a compliant axis that
should have been stiff lets the tool drift without limit) or the most (``compliant``) compliant axes among
the plausible counts, the most probable count (``likely``: the learner's best guess), the thesis' count by
BIC (eqs. 4.5-4.7; ``bic``: what a benchmark of the learner runs) when it is plausible, else the most
probable, or nothing (``fail``: :class:`~lmc_learning.preprocess.LearningError`).

``likely`` and ``bic`` differ where the probabilities are nearly flat: the probability averages over every
orientation of the compliant subspace, BIC judges the principal directions the demonstrations moved along
(a tool pressed into a valley's bottom and slid along it: probabilities 0.35 / 0.33 / 0.32 for 0 / 1 / 2
axes, BIC 2)."""


# ------------------------------------------------------------------------- one part (trans or rot)
@dataclass
class MotionLMC:
    """What was learned for translation or rotation (``kind_``). Learned values end in ``_``.

    Attributes
    ----------
    kind_ : str
        "translation" or "rotation".
    moved_ : bool
        Some demonstration moved in this part at all.
    three_dof_ : bool
        Virtual work says the environment moved the tool: all three axes compliant, no direction.
    work_environment_, work_teacher_ : float
        J (N m rad for rotation).
    desired_direction_ : array (3,) or None
        World frame, unit.
    candidate_direction_ : array (3,) or None
        The Chebyshev centre even when rejected by the inlier test.
    inlier_fraction_ : float or None
    eps_ : float or None
        Pyramid half-width the vote ended with, rad.
    vote_ : SectorVote or None
    psi_ : array (J, 3)
        Mean motion directions per demonstration.
    compliant_axes_ : array (d, 3)
    compliant_axes_determined_ : bool
        Same as ``count_determined_`` (False with a single demonstration).
    bic_ : dict {d: BIC}
        A diagnostic: the count written is decided by ``p_n_axes_``.
    bic_margin_ : float
    stiffness_, damping_ : arrays (3, 3)
    speed_ : float
        m/s or rad/s along the desired direction (0 without one).
    mean_speed_ : float
        Mean speed over the moving samples.
    n_samples_ : int
        Moving samples used.
    p_n_axes_ : dict {d: float}
        Probability of each compliant-axis count d = 0 .. 3 (:mod:`lmc_learning.lmc.confidence`).
    count_determined_ : bool
        The most probable count reaches the learner's ``p_threshold`` (and there are >= 2 demonstrations).
    plausible_counts_ : list of int
        The most probable counts holding ``p_threshold`` of the probability (one when determined).
    direction_cone_deg_ : float or None
        95 % cone around the desired direction (None without one).
    axes_cone_deg_ : float or None
        95 % cone of the compliant axes' tilt (0 when the count fixes them; None when not computed).
    n_effective_ : float
        Effective independent samples per moving demonstration (mean), from the autocorrelation time.
    posterior_ : AxisCountPosterior or None
    suggest_ : dict or None
        ``{"start_position": [x, y, z], "why": str}`` when the count is undetermined.
    warnings_ : list of str
    """

    kind_: str
    moved_: bool = False
    three_dof_: bool = False
    work_environment_: float = 0.0
    work_teacher_: float = 0.0
    desired_direction_: np.ndarray | None = None
    candidate_direction_: np.ndarray | None = None
    inlier_fraction_: float | None = None
    eps_: float | None = None
    vote_: SectorVote | None = None
    psi_: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    compliant_axes_: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    compliant_axes_determined_: bool = True
    bic_: dict = field(default_factory=dict)
    bic_margin_: float = float("inf")
    stiffness_: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    damping_: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    speed_: float = 0.0
    mean_speed_: float = 0.0
    n_samples_: int = 0
    p_n_axes_: dict = field(default_factory=lambda: {0: 1.0, 1: 0.0, 2: 0.0, 3: 0.0})
    count_determined_: bool = True
    plausible_counts_: list = field(default_factory=lambda: [0])
    direction_cone_deg_: float | None = None
    axes_cone_deg_: float | None = 0.0
    n_effective_: float = 0.0
    posterior_: AxisCountPosterior | None = None
    suggest_: dict | None = None
    warnings_: list = field(default_factory=list)

    @property
    def n_compliant_axes_(self):
        return len(self.compliant_axes_)


def vote_weights(demo_index, is_free, free_time, contact_time, min_time_s=0.2):
    """Vote weights: every demonstration counts equally; within one, free-space and contact samples too.

    A demonstration with at least ``min_time_s`` of both free-space and contact motion gives half its vote
    to each kind (so the short free descent that pins the valley's across-direction is not outvoted by the
    long slide, whose sectors bound that direction only loosely); otherwise its samples share its vote
    equally.

    Parameters
    ----------
    demo_index : array of int, shape (n,)
        Source demonstration of each sector.
    is_free : array of bool, shape (n,)
    free_time, contact_time : array, shape (J,)
        Seconds of free-space / contact motion of each demonstration (before any subsampling).

    Returns
    -------
    weights : array, shape (n,)
        Sum to 1.
    n_voting : int
        Demonstrations with at least one sector.
    """
    demo_index = np.asarray(demo_index)
    is_free = np.asarray(is_free, bool)
    w = np.zeros(len(demo_index))
    voting = np.unique(demo_index)
    for j in voting:
        m = demo_index == j
        mf, mc = m & is_free, m & ~is_free
        if free_time[j] >= min_time_s and contact_time[j] >= min_time_s and mf.any() and mc.any():
            w[mf] = 0.5 / np.count_nonzero(mf)
            w[mc] = 0.5 / np.count_nonzero(mc)
        else:
            w[m] = 1.0 / np.count_nonzero(m)
    return w / max(len(voting), 1), len(voting)


def part_moved(motion, moving, dt, demo_index, n_demos, min_motion_s, min_displacement):
    """Which demonstrations really moved in this part (translation or rotation).

    Moved = moving for at least ``min_motion_s`` *and* a net displacement ``|sum(motion dt)|`` over the
    moving samples of at least ``min_displacement`` (m or rad): the few degrees a held tool wobbles while
    sliding are not a rotation.

    Parameters
    ----------
    motion : array, shape (N, 3)
        m/s or rad/s, world frame.
    moving : array of bool, shape (N,)
    dt : array, shape (N,)
        s.
    demo_index : array of int, shape (N,)

    Returns
    -------
    moved : array of bool, shape (n_demos,)
    """
    out = np.zeros(n_demos, dtype=bool)
    for j in range(n_demos):
        m = moving & (demo_index == j)
        disp = np.linalg.norm((motion[m] * dt[m, None]).sum(0)) if m.any() else 0.0
        out[j] = dt[m].sum() >= min_motion_s and disp >= min_displacement
    return out


def choose_count(p, threshold, when_unsure="stiff", max_count=3, bic_count=None):
    """The decision rule for the compliant-axis count.

    Parameters
    ----------
    p : dict {d: float}
        Probability of each count.
    threshold : float
        A count is determined when its probability reaches this.
    when_unsure : str
        One of :data:`WHEN_UNSURE`; ``fail`` chooses as ``stiff`` here (the estimator raises).
    max_count : int
        Largest count that can be written (2 with a desired direction).
    bic_count : int, optional
        The count BIC chose (``when_unsure="bic"``; without it ``bic`` chooses as ``likely``).

    Returns
    -------
    n : int
    determined : bool
    plausible : list of int
        :func:`~lmc_learning.lmc.confidence.credible_counts` at ``threshold``.
    """
    plausible = credible_counts(p, threshold)
    if len(plausible) == 1:
        return min(plausible[0], max_count), True, plausible
    if when_unsure == "bic" and bic_count is not None and bic_count in plausible:
        return min(bic_count, max_count), False, plausible
    if when_unsure in ("likely", "bic"):  # ties go to the fewer axes, as "stiff" does
        n = max(plausible, key=lambda d: (p.get(d, 0.0), -d))
    else:
        n = max(plausible) if when_unsure == "compliant" else min(plausible)
    return min(n, max_count), False, plausible


def learn_motion(kind, motion, env, labels, use, dt, demo_index, n_demos, *, eps, eps_in_plane, max_eps, grid_size,
                 min_inlier_fraction, sigma, stiffness, mass, compliant_damping, min_work, min_motion_s, min_displacement,
                 max_samples_per_demo, p_threshold=0.9, when_unsure="stiff", cone_scale=None):
    """Steps 2-5 of the LMC flow for translation or rotation, on the concatenated demonstrations.

    Parameters
    ----------
    kind : str
        "translation" (``motion`` = v in m/s, ``env`` = F_m in N) or "rotation" (omega rad/s, T_m N m).
    motion, env : arrays, shape (N, 3)
        World frame.
    labels : array of int, shape (N,)
        FREE / CONTACT / STATIONARY.
    use : array of bool, shape (N,)
        False for excluded samples (impacts).
    dt : array, shape (N,)
        s.
    demo_index : array of int, shape (N,)
        0 .. n_demos - 1.
    other parameters
        See :class:`LMCLearner`.

    Returns
    -------
    MotionLMC
    """
    out = MotionLMC(kind_=kind)
    moving = use & (labels != STATIONARY)
    moved = part_moved(motion, moving, dt, demo_index, n_demos, min_motion_s, min_displacement)
    K_stiff, D_stiff = stiffness_damping(np.zeros((0, 3)), stiffness, mass, compliant_damping)
    out.stiffness_, out.damping_ = K_stiff, D_stiff
    if not moved.any():
        out.psi_ = np.zeros((n_demos, 3))
        return out
    out.moved_ = True
    sel = moving & moved[demo_index]
    out.n_samples_ = int(sel.sum())
    speeds = np.linalg.norm(motion, axis=1)
    out.mean_speed_ = float((speeds[sel] * dt[sel]).sum() / dt[sel].sum())

    # 2. virtual work (on the smoothed motion) over all used samples of the demonstrations that moved
    wsel = use & moved[demo_index]
    three, w_env, w_teach = three_dof_test(virtual_work(env[wsel], motion[wsel], dt[wsel]), min_work)
    out.three_dof_, out.work_environment_, out.work_teacher_ = three, w_env, w_teach
    u = unit(motion)
    out.psi_ = mean_motion_directions([u[sel & (demo_index == j)] for j in range(n_demos)])
    # confidence inputs: each moving demonstration's mean direction, the covariance of that mean and its
    # autocorrelation time (samples), from its own samples in time order
    moved_j = np.flatnonzero(moved)
    stats = [mean_direction_covariance(u[sel & (demo_index == j)]) for j in moved_j]
    psi_cov = np.array([c for _, c, _ in stats]).reshape(-1, 3, 3)
    tau = np.ones(n_demos)
    tau[moved_j] = [t for _, _, t in stats]
    n_mov = np.array([np.count_nonzero(sel & (demo_index == j)) for j in moved_j])
    out.n_effective_ = float(np.mean(n_mov / tau[moved_j]))
    work = virtual_work(env, motion, dt)
    p3 = three_dof_probability([work[wsel & (demo_index == j)] for j in moved_j], min_work)
    if three:
        post = axis_count_posterior(out.psi_[moved_j], psi_cov, None, (sigma / 20.0, sigma))
        out.posterior_ = post
        out.p_n_axes_ = {d: p3 * (d == 3) + (1.0 - p3) * post.p.get(d, 0.0) for d in range(4)}
        out.plausible_counts_ = credible_counts(out.p_n_axes_, p_threshold)
        out.count_determined_ = out.plausible_counts_ == [3] and n_demos >= 2
        out.compliant_axes_determined_ = out.count_determined_
        out.compliant_axes_ = np.eye(3)
        out.axes_cone_deg_ = 0.0
        out.stiffness_, out.damping_ = np.zeros((3, 3)), compliant_damping * np.eye(3)
        if not out.count_determined_:
            out.warnings_.append(f"{kind}: 3-DoF compliance undetermined (probability {out.p_n_axes_[3]:.2f} "
                                 f"that the environment's work surplus exceeds {min_work} < {p_threshold}); "
                                 f"kept 3-DoF")
        return out

    # 3. sectors, equal weight per demonstration, at most max_samples_per_demo each
    idx_all = []
    for j in np.flatnonzero(moved):
        ij = np.flatnonzero(sel & (demo_index == j))
        if len(ij) > max_samples_per_demo:
            ij = ij[np.linspace(0, len(ij) - 1, max_samples_per_demo).round().astype(int)]
        idx_all.append(ij)
    idx = np.concatenate(idx_all)
    a = u[idx]
    is_free = labels[idx] == FREE
    b = np.where(is_free[:, None], a, -unit(env[idx]))
    ok = np.einsum("ij,ij->i", a, b) > np.cos(np.deg2rad(170.0))  # antiparallel: no sector
    idx, a, b, is_free = idx[ok], a[ok], b[ok], is_free[ok]
    t_free = np.array([dt[sel & (demo_index == j) & (labels == FREE)].sum() for j in range(n_demos)])
    t_cont = np.array([dt[sel & (demo_index == j) & (labels == CONTACT)].sum() for j in range(n_demos)])
    w, n_moved = vote_weights(demo_index[idx], is_free, t_free, t_cont, min_motion_s)
    # widen the pyramids step by step (x1.5) until enough votes agree or max_eps is reached: a small
    # tolerance makes the estimate a robust mode of the sectors, the widening degrades gracefully with noise
    e = eps
    while True:
        ein = None if eps_in_plane is None else max(eps_in_plane, e)
        vote = desired_direction_by_sectors(a, b, w, demo_index[idx], is_free, e, ein, grid_size)
        if vote.inlier_fraction >= min_inlier_fraction or e >= max_eps - 1e-12:
            break
        e = min(e * 1.5, max_eps)
    out.vote_ = vote
    out.eps_ = e
    out.inlier_fraction_ = vote.inlier_fraction
    out.candidate_direction_ = vote.direction
    if vote.inlier_fraction >= min_inlier_fraction:
        out.desired_direction_ = vote.direction
        if e > eps:
            out.warnings_.append(f"{kind}: sectors widened from {np.rad2deg(eps):.1f} to {np.rad2deg(e):.1f} deg "
                                 f"before {min_inlier_fraction:.0%} of the votes agreed: noisy demonstrations, "
                                 f"the direction is less certain")
    elif vote.inlier_fraction >= min_inlier_fraction - 0.15:
        out.warnings_.append(f"{kind}: no desired direction, but the inlier fraction {vote.inlier_fraction:.2f} "
                             f"(sectors widened to {np.rad2deg(e):.1f} deg) is close to the threshold "
                             f"{min_inlier_fraction:.2f}")

    # 4. compliant axes: BIC (kept as a diagnostic), then the probability of each count decides
    dd = out.desired_direction_
    fit = compliant_axes_bic(out.psi_, dd, sigma)
    out.bic_, out.bic_margin_ = fit.bic, fit.margin
    post = axis_count_posterior(out.psi_[moved_j], psi_cov, dd, (sigma / 20.0, sigma))
    out.posterior_ = post
    out.p_n_axes_ = {d: p3 * (d == 3) + (1.0 - p3) * post.p.get(d, 0.0) for d in range(4)}
    n_axes, determined, plausible = choose_count(out.p_n_axes_, p_threshold, when_unsure, post.p_dim, fit.n_axes)
    out.count_determined_ = determined and n_demos >= 2
    out.plausible_counts_ = plausible if n_demos >= 2 or len(plausible) > 1 else sorted({*plausible, fit.n_axes})
    out.compliant_axes_determined_ = out.count_determined_
    out.compliant_axes_ = fit.axes if n_axes == fit.n_axes else _signed_rows(post.axes[n_axes])
    out.axes_cone_deg_ = float(post.axes_cone_deg[n_axes])
    if dd is not None:
        out.direction_cone_deg_ = direction_cone(psi_cov, dd, cone_scale)
    if not out.count_determined_ and n_demos >= 2:
        ps = " | ".join(f"{d} {out.p_n_axes_[d]:.2f}" for d in range(post.p_dim + 1))
        out.warnings_.append(f"{kind}: compliant-axis count undetermined (probability per count: {ps}; none "
                             f"reaches {p_threshold}); wrote {n_axes} ({when_unsure} of {plausible})")
    if n_demos < 2:
        out.warnings_.append(
            f"single demonstration: {kind} compliant axes undetermined because the count is compared across "
            f"demonstrations and one cannot show which of its motions the environment caused; using "
            f"{n_axes} axis/axes ({when_unsure}). Give two or more demonstrations that use the environment "
            f"differently.")
    if n_demos >= 2 and fit.n_axes > 0 and n_axes == fit.n_axes:
        weakest = float(np.abs(fit_psi_along(out.psi_, fit.axes[-1])).max())
        if weakest < 3 * sigma:
            out.warnings_.append(f"{kind}: compliant axis {fit.n_axes} rests on mean motions of at most "
                                 f"{weakest:.2f} along it, under 3 sigma ({3 * sigma:.2f}); it may be teacher noise")
    if n_demos >= 2 and n_axes > n_moved:
        out.warnings_.append(f"{kind}: {n_axes} compliant axes from {n_moved} demonstrations that moved; "
                             f"the count is not well determined")

    # 5. stiffness, damping, speed
    out.stiffness_, out.damping_ = stiffness_damping(out.compliant_axes_, stiffness, mass, compliant_damping)
    if dd is not None:
        along = np.abs(motion[sel] @ dd)
        out.speed_ = float((along * dt[sel]).sum() / dt[sel].sum())
    return out


def _suggestion(r, starts):
    """The next demonstration to ask for when ``r``'s count is undetermined, as a plain dict (or None).

    Parameters
    ----------
    r : MotionLMC
    starts : array, shape (J, 3)
        Start positions of the demonstrations, world frame, m.
    """
    if not r.moved_ or r.count_determined_ or r.posterior_ is None or len(r.plausible_counts_) < 2:
        return None
    lo, hi = min(r.plausible_counts_), max(r.plausible_counts_)
    hi = min(hi, r.posterior_.p_dim)
    if lo >= hi:
        return None
    moved = np.linalg.norm(r.psi_, axis=1) > 0
    start, e = suggest_start(r.posterior_, r.psi_[moved], starts[moved], lo, hi)
    axis = "[" + ", ".join(f"{v:+.2f}" for v in e) + "]"
    ps = f"p({lo}) = {r.p_n_axes_[lo]:.2f}, p({hi}) = {r.p_n_axes_[hi]:.2f}"
    if r.kind_ == "translation":
        why = (f"unsure whether {axis} is compliant ({lo} or {hi} compliant axes: {ps}); a demonstration starting "
               f"here, moved along {axis} from the others, shows whether the environment moves the tool along it")
        return {"start_position": [float(v) for v in start], "why": why}
    why = (f"unsure whether the rotation about {axis} is compliant ({lo} or {hi} compliant axes: {ps}); "
           f"demonstrate once more turning with a push about {axis}")
    return {"start_position": [float(v) for v in starts[moved].mean(0)], "push_axis": [float(v) for v in e],
            "why": why}


def confidence_dict(r, p_threshold, when_unsure):
    """The ``confidence`` block of one motion part (plain types) for the policy file.

    Parameters
    ----------
    r : MotionLMC
    p_threshold : float
    when_unsure : str
    """
    out = {"n_axes": int(len(r.compliant_axes_)),
           "p_n_axes": {str(d): float(round(r.p_n_axes_.get(d, 0.0), 6)) for d in range(4)},
           "determined": bool(r.count_determined_),
           "p_threshold": float(p_threshold),
           "when_unsure": str(when_unsure),
           "plausible_counts": [int(d) for d in r.plausible_counts_],
           "direction_cone_deg": None if r.direction_cone_deg_ is None or not np.isfinite(r.direction_cone_deg_)
           else float(r.direction_cone_deg_),
           "axes_cone_deg": None if r.axes_cone_deg_ is None else float(r.axes_cone_deg_),
           "n_effective": float(r.n_effective_)}
    s = sum(out["p_n_axes"].values())
    out["p_n_axes"] = {k: v / s for k, v in out["p_n_axes"].items()} if s > 0 else out["p_n_axes"]
    if r.suggest_:
        out["suggest"] = dict(r.suggest_)
    return out


def _signed_rows(axes):
    """Orthonormal rows spanning ``axes`` (d, 3), each signed so its largest component is positive."""
    A = np.asarray(axes, float).reshape(-1, 3)
    if not len(A):
        return A
    A = np.linalg.qr(A.T)[0].T * 1.0
    return A * np.sign(A[np.arange(len(A)), np.argmax(np.abs(A), axis=1)])[:, None]


# ------------------------------------------------------------------------------------- estimator
class LMCLearner:
    """Learn an LMC phase (desired directions, compliant axes, stiffness) from demonstrations.

    scikit-learn-like: constructor arguments are stored unchanged, :meth:`fit` returns ``self``, learned
    values end in ``_``.

    Parameters
    ----------
    eps_deg : float
        Initial widening of each sector, out of plane and in plane (deg). Small on purpose: the winning
        cell of the vote is then a robust mode of the sectors and the Chebyshev centre of the inliers'
        intersection stays near it (a wide tolerance makes every sample an inlier and the centre a
        midrange of the noise).
    max_eps_deg : float
        The widening grows by x1.5 up to this (deg) until ``min_inlier_fraction`` of the votes agree;
        if they never do there is no desired direction.
    eps_in_plane_deg : float or None
        In-plane widening (deg); None: the current out-of-plane one.
    grid_size : int
        Coarse voting grid, 48 x 48 over the quadrilaterals' span (refined 16 x 16 around the best cell).
    min_inlier_fraction : float
        Below this fraction of the (per-demonstration-weighted) votes there is no desired direction.
    sigma, rot_sigma : float
        Teacher noise as a direction residual for BIC (translation, rotation; None: ``sigma``); the
        probability of each compliant-axis count averages over a teacher deviation from ``sigma / 20`` to
        ``sigma`` (:data:`lmc_learning.lmc.confidence.SIGMA_RANGE`).
    stiffness, rot_stiffness : float
        N/m and N m/rad on the non-compliant axes.
    mass, inertia : float
        Apparent mass (kg) and inertia (kg m^2) for critical damping ``2 sqrt(k m)``.
    compliant_damping, rot_compliant_damping : float
        Damping along compliant axes, N s/m and N m s/rad.
    window_s, polyorder : float, int
        Savitzky-Golay smoothing differentiator.
    speed_threshold, rot_speed_threshold : float
        m/s, rad/s below which a sample is stationary.
    force_threshold, torque_threshold : float
        N, N m above which a sample is in contact.
    impact_skip_s : float
        Time after each contact onset left out (impact spikes), s.
    min_work, min_rot_work : float
        Minimum surplus of environment work (J, N m rad) for 3-DoF compliance.
    min_motion_s : float
        A demonstration moved in a part only if it moved for this long, s ...
    min_travel_m, min_rotation_deg : float
        ... and its net translation / rotation over the moving samples reached this (m, deg).
    max_samples_per_demo : int
        Sectors used per demonstration (evenly spaced); keeps learning fast.
    p_threshold : float
        A compliant-axis count is determined when its probability reaches this (0.9); below, the count is
        undetermined and marked so in the policy (the executor refuses such a policy unless told otherwise).
    when_unsure : str
        What an undetermined count writes, one of :data:`WHEN_UNSURE`: ``stiff`` (default) the fewest,
        ``compliant`` the most compliant axes among the plausible counts, ``likely`` the most probable,
        ``bic`` BIC's count if plausible; ``fail`` raises LearningError.
    cone_scale : float or None
        The desired direction's 95 % cone over its per-demonstration standard error; None:
        :data:`lmc_learning.lmc.confidence.DIRECTION_CONE_SCALE` (docs/LEARNING.md, "Confidence").

    Attributes
    ----------
    translation_, rotation_ : MotionLMC
    pitch_ : float or None
        m/rad (mean translational / mean rotational speed).
    n_demos_, n_samples_, n_dropped_nan_ : int
    dropped_nan_per_demo_ : list of int
    demo_names_ : list of str
    warnings_ : list of str
    """

    def __init__(self, eps_deg=4.0, max_eps_deg=16.0, eps_in_plane_deg=None, grid_size=48, min_inlier_fraction=0.6, sigma=0.1,
                 rot_sigma=None, stiffness=500.0, rot_stiffness=20.0, mass=2.0, inertia=0.05, compliant_damping=20.0,
                 rot_compliant_damping=0.5, window_s=0.1, polyorder=2, speed_threshold=0.003,
                 rot_speed_threshold=0.05, force_threshold=1.5, torque_threshold=0.1, impact_skip_s=0.02,
                 min_work=0.02, min_rot_work=0.01, min_motion_s=0.2, min_travel_m=0.005, min_rotation_deg=5.0,
                 max_samples_per_demo=150, p_threshold=0.9, when_unsure="stiff", cone_scale=None):
        self.eps_deg = eps_deg
        self.max_eps_deg = max_eps_deg
        self.eps_in_plane_deg = eps_in_plane_deg
        self.grid_size = grid_size
        self.min_inlier_fraction = min_inlier_fraction
        self.sigma = sigma
        self.rot_sigma = rot_sigma
        self.stiffness = stiffness
        self.rot_stiffness = rot_stiffness
        self.mass = mass
        self.inertia = inertia
        self.compliant_damping = compliant_damping
        self.rot_compliant_damping = rot_compliant_damping
        self.window_s = window_s
        self.polyorder = polyorder
        self.speed_threshold = speed_threshold
        self.rot_speed_threshold = rot_speed_threshold
        self.force_threshold = force_threshold
        self.torque_threshold = torque_threshold
        self.impact_skip_s = impact_skip_s
        self.min_work = min_work
        self.min_rot_work = min_rot_work
        self.min_motion_s = min_motion_s
        self.min_travel_m = min_travel_m
        self.min_rotation_deg = min_rotation_deg
        self.max_samples_per_demo = max_samples_per_demo
        self.p_threshold = p_threshold
        self.when_unsure = when_unsure
        self.cone_scale = cone_scale

    _PARAMS = ("eps_deg", "max_eps_deg", "eps_in_plane_deg", "grid_size", "min_inlier_fraction", "sigma", "rot_sigma", "stiffness",
               "rot_stiffness", "mass", "inertia", "compliant_damping", "rot_compliant_damping", "window_s",
               "polyorder", "speed_threshold", "rot_speed_threshold", "force_threshold", "torque_threshold",
               "impact_skip_s", "min_work", "min_rot_work", "min_motion_s", "min_travel_m", "min_rotation_deg",
               "max_samples_per_demo", "p_threshold", "when_unsure", "cone_scale")

    def get_params(self):
        """Constructor arguments as a dict."""
        return {k: getattr(self, k) for k in self._PARAMS}

    def _check_params(self):
        for k in ("eps_deg", "stiffness", "rot_stiffness", "mass", "inertia", "sigma", "window_s"):
            v = getattr(self, k)
            if not np.isfinite(v) or v <= 0:
                raise LearningError(f"LMCLearner: {k} must be a positive number, got {v!r}")
        if not 0.0 < self.min_inlier_fraction <= 1.0:
            raise LearningError(f"LMCLearner: min_inlier_fraction must be in (0, 1], got {self.min_inlier_fraction!r}")
        if isinstance(self.p_threshold, bool) or not isinstance(self.p_threshold, (int, float)) \
                or not 0.5 <= self.p_threshold < 1.0:
            raise LearningError(f"LMCLearner: p_threshold must be a probability in [0.5, 1), got {self.p_threshold!r}")
        if self.when_unsure not in WHEN_UNSURE:
            raise LearningError(f"LMCLearner: when_unsure must be one of {list(WHEN_UNSURE)}, got {self.when_unsure!r}")
        if self.cone_scale is not None and (not np.isfinite(self.cone_scale) or self.cone_scale <= 0):
            raise LearningError(f"LMCLearner: cone_scale must be a positive number, got {self.cone_scale!r}")

    def fit(self, demos):
        """Learn from demonstrations.

        Parameters
        ----------
        demos : list of lmc_msgs_py.demo.Demo
            World frame, any rate (500 Hz typical), concatenated for learning.

        Returns
        -------
        self

        Raises
        ------
        DemoError
            A demonstration without motion, too short, not in the world frame ...
        LearningError
            No demonstrations, or bad parameters.
        """
        self._check_params()
        if isinstance(demos, Demo):
            demos = [demos]
        if demos is None or len(demos) == 0:
            raise LearningError("no demonstrations given")
        preps = []
        for i, d in enumerate(demos):
            if not isinstance(d, Demo):
                raise LearningError(f"demonstration {i} is not a Demo (got {type(d).__name__})")
            preps.append(prepare_demo(d, i, window_s=self.window_s, polyorder=self.polyorder,
                                      speed_threshold=self.speed_threshold,
                                      rot_speed_threshold=self.rot_speed_threshold,
                                      force_threshold=self.force_threshold, torque_threshold=self.torque_threshold,
                                      impact_skip_s=self.impact_skip_s))
        for p in preps:
            one = np.zeros(len(p), dtype=int)
            mov_t = (p.labels_trans != STATIONARY) & ~p.exclude_trans
            mov_r = (p.labels_rot != STATIONARY) & ~p.exclude_rot
            if not (part_moved(p.velocity, mov_t, p.dt, one, 1, self.min_motion_s, self.min_travel_m)[0]
                    or part_moved(p.omega, mov_r, p.dt, one, 1, self.min_motion_s,
                                  np.deg2rad(self.min_rotation_deg))[0]):
                label = f"demonstration {p.index} ({p.name!r})" if p.name else f"demonstration {p.index}"
                travel = float(np.linalg.norm((p.velocity[mov_t] * p.dt[mov_t, None]).sum(0)))
                turn = float(np.linalg.norm((p.omega[mov_r] * p.dt[mov_r, None]).sum(0)))
                raise DemoError(f"{label} has no motion: it moves {travel * 1000:.1f} mm in {p.dt[mov_t].sum():.2f} s and "
                                f"turns {np.rad2deg(turn):.1f} deg in {p.dt[mov_r].sum():.2f} s (needs "
                                f"{self.min_travel_m * 1000:.0f} mm or {self.min_rotation_deg:.0f} deg over at least "
                                f"{self.min_motion_s} s above {self.speed_threshold * 1000:.0f} mm/s / "
                                f"{np.rad2deg(self.rot_speed_threshold):.1f} deg/s)")
        cat = lambda attr: np.concatenate([getattr(p, attr) for p in preps])  # noqa: E731
        demo_index = np.concatenate([np.full(len(p), p.index) for p in preps])
        use_t, use_r = ~cat("exclude_trans"), ~cat("exclude_rot")
        dt = cat("dt")
        J = len(preps)
        common = dict(eps=np.deg2rad(self.eps_deg), max_eps=np.deg2rad(max(self.max_eps_deg, self.eps_deg)),
                      eps_in_plane=None if self.eps_in_plane_deg is None else np.deg2rad(self.eps_in_plane_deg),
                      grid_size=self.grid_size, min_inlier_fraction=self.min_inlier_fraction,
                      min_motion_s=self.min_motion_s, max_samples_per_demo=self.max_samples_per_demo,
                      p_threshold=self.p_threshold, when_unsure=self.when_unsure, cone_scale=self.cone_scale)
        v, om = cat("velocity"), cat("omega")
        lt, lr = cat("labels_trans"), cat("labels_rot")
        self.translation_ = learn_motion("translation", v, cat("force"), lt, use_t, dt, demo_index, J,
                                         sigma=self.sigma, stiffness=self.stiffness, mass=self.mass,
                                         compliant_damping=self.compliant_damping, min_work=self.min_work,
                                         min_displacement=self.min_travel_m, **common)
        self.rotation_ = learn_motion("rotation", om, cat("torque"), lr, use_r, dt, demo_index, J,
                                      sigma=self.sigma if self.rot_sigma is None else self.rot_sigma,
                                      stiffness=self.rot_stiffness, mass=self.inertia,
                                      compliant_damping=self.rot_compliant_damping, min_work=self.min_rot_work,
                                      min_displacement=np.deg2rad(self.min_rotation_deg), **common)
        self.pitch_, self.mean_speed_, self.mean_rot_speed_ = pitch(v, om, use_t & (lt != STATIONARY),
                                                                    use_r & (lr != STATIONARY), dt)
        tr, ro = self.translation_, self.rotation_
        if not (tr.moved_ and ro.moved_):
            self.pitch_ = None
        # speeds consistent with the pitch when both directions exist (condition 4)
        if tr.desired_direction_ is not None and ro.desired_direction_ is not None and self.pitch_:
            ro.speed_ = tr.speed_ / self.pitch_
        self.n_demos_ = J
        self.n_samples_ = int(sum(len(p) for p in preps))
        self.dropped_nan_per_demo_ = [p.n_dropped_nan for p in preps]
        self.n_dropped_nan_ = int(sum(self.dropped_nan_per_demo_))
        self.demo_names_ = [p.name for p in preps]
        self.warnings_ = []
        if self.n_dropped_nan_:
            self.warnings_.append(f"dropped {self.n_dropped_nan_} samples with NaN values "
                                  f"(per demonstration: {self.dropped_nan_per_demo_})")
        seen = set()
        for w in tr.warnings_ + ro.warnings_:
            if w not in seen:
                seen.add(w)
                self.warnings_.append(w)
        self._prepared = preps
        starts = np.array([p.position[0] for p in preps])
        for r in (tr, ro):
            r.suggest_ = _suggestion(r, starts)
        unsure = [r for r in (tr, ro) if r.moved_ and not r.count_determined_ and J >= 2]
        if self.when_unsure == "fail" and unsure:
            r = unsure[0]
            ps = ", ".join(f"{d}: {r.p_n_axes_[d]:.2f}" for d in sorted(r.p_n_axes_) if r.p_n_axes_[d] >= 0.005)
            hint = ""
            if r.suggest_:
                sp = ", ".join(f"{v:.3f}" for v in r.suggest_["start_position"])
                hint = f"; record one more demonstration from [{sp}] m ({r.suggest_['why']})"
            raise LearningError(f"{r.kind_} compliant-axis count undetermined (probability {ps}; expected one count "
                                f">= {self.p_threshold}) and --when-unsure fail{hint}; or choose --when-unsure "
                                f"stiff|compliant")
        return self

    # ------------------------------------------------------------------------------- outputs
    def _check_fitted(self):
        if not hasattr(self, "translation_"):
            raise LearningError("LMCLearner is not fitted: call fit(demos) first")

    @property
    def pitch_for_policy_(self):
        """The pitch when both desired directions exist (then the speeds are tied by it), else None."""
        self._check_fitted()
        both = self.translation_.desired_direction_ is not None and self.rotation_.desired_direction_ is not None
        return self.pitch_ if both else None

    def to_phase_dict(self, name="lmc"):
        """One phase of an ``lmc-policy/1`` file (plain types), for ``lmc_msgs_py.policy.new_policy``."""
        self._check_fitted()

        def part(r):
            return {"desired_direction": None if r.desired_direction_ is None else [float(x) for x in r.desired_direction_],
                    "speed": float(r.speed_),
                    "compliant_axes": [[float(x) for x in a] for a in r.compliant_axes_],
                    "stiffness": np.asarray(r.stiffness_, float).tolist(),
                    "damping": np.asarray(r.damping_, float).tolist(),
                    "confidence": confidence_dict(r, self.p_threshold, self.when_unsure)}

        def diag(r):
            return {"moved": bool(r.moved_), "three_dof": bool(r.three_dof_),
                    "inlier_fraction": None if r.inlier_fraction_ is None else float(r.inlier_fraction_),
                    "bic": {str(k): float(v) for k, v in r.bic_.items()},
                    "compliant_axes_determined": bool(r.compliant_axes_determined_),
                    "work_environment": float(r.work_environment_), "work_teacher": float(r.work_teacher_),
                    "n_samples": int(r.n_samples_), "mean_speed": float(r.mean_speed_)}

        return {"name": str(name), "kind": "lmc",
                "translation": part(self.translation_), "rotation": part(self.rotation_),
                "pitch": None if self.pitch_for_policy_ is None else float(self.pitch_for_policy_),
                "diagnostics": {"n_demos": int(self.n_demos_), "n_samples": int(self.n_samples_),
                                "dropped_nan": int(self.n_dropped_nan_),
                                "pitch_measured": None if self.pitch_ is None else float(self.pitch_),
                                "inlier_fraction": {"translation": diag(self.translation_)["inlier_fraction"],
                                                    "rotation": diag(self.rotation_)["inlier_fraction"]},
                                "bic": {"translation": diag(self.translation_)["bic"],
                                        "rotation": diag(self.rotation_)["bic"]},
                                "translation": diag(self.translation_), "rotation": diag(self.rotation_),
                                "warnings": list(self.warnings_)}}

    def to_policy(self, name="lmc", bags=()):
        """A whole one-phase policy dict (``lmc_msgs_py.policy.new_policy``)."""
        return new_policy([self.to_phase_dict(name)], bags=bags)

    def summary(self):
        """Short human summary: directions in degrees from the axes, compliant axes, inliers, BIC table."""
        self._check_fitted()
        lines = [f"LMC from {self.n_demos_} demonstration(s), {self.n_samples_} samples"
                 f" ({self.n_dropped_nan_} NaN samples dropped)"]
        if self.pitch_ is not None:
            lines.append(f"pitch: {self.pitch_:.4g} m/rad (mean {self.mean_speed_ * 1000:.1f} mm/s over "
                         f"{np.rad2deg(self.mean_rot_speed_):.1f} deg/s)")
        else:
            lines.append("pitch: none (translation or rotation never moves)")
        for r, speed_unit in ((self.translation_, "m/s"), (self.rotation_, "rad/s")):
            lines.append(f"{r.kind_}:")
            if not r.moved_:
                lines.append("  no motion: held stiff")
                continue
            lines.append(f"  virtual work: teacher {r.work_teacher_:.3g}, environment {r.work_environment_:.3g}"
                         + (" -> 3-DoF compliant (the environment moved the tool), no desired direction"
                            if r.three_dof_ else ""))
            if r.three_dof_:
                ps = " | ".join(f"{d} {r.p_n_axes_.get(d, 0.0):.2f}" for d in range(4))
                lines.append(f"  p(compliant axes = 0 | 1 | 2 | 3): {ps} -> "
                             + ("determined" if r.count_determined_ else "UNDETERMINED"))
                continue
            if r.desired_direction_ is not None:
                lines.append(f"  desired direction {describe_direction(r.desired_direction_)}, speed "
                             f"{r.speed_:.4g} {speed_unit}")
            else:
                lines.append("  no desired direction (sectors disagree)")
            if r.inlier_fraction_ is not None:
                lines.append(f"  inliers {r.inlier_fraction_:.2f} of the votes (threshold {self.min_inlier_fraction})")
            det = "" if r.compliant_axes_determined_ else (" (undetermined: single demonstration)"
                                                           if self.n_demos_ < 2 else " (undetermined)")
            if len(r.compliant_axes_):
                lines.append(f"  compliant axes ({len(r.compliant_axes_)}){det}:")
                for a in r.compliant_axes_:
                    lines.append(f"    {describe_direction(a, signed=False)}")
            else:
                lines.append(f"  compliant axes: none{det}")
            ps = " | ".join(f"{d} {r.p_n_axes_.get(d, 0.0):.2f}" for d in range(4))
            verdict = "determined" if r.count_determined_ else (
                f"UNDETERMINED (below {self.p_threshold}; wrote {len(r.compliant_axes_)}: --when-unsure "
                f"{self.when_unsure}; the executor refuses it unless allowed)")
            lines.append(f"  p(compliant axes = 0 | 1 | 2 | 3): {ps} -> {verdict}")
            cone = r.direction_cone_deg_
            lines.append("  95% cones: desired direction "
                         + ("-" if cone is None or not np.isfinite(cone) else f"{cone:.1f} deg")
                         + ", compliant axes "
                         + ("-" if r.axes_cone_deg_ is None else f"{r.axes_cone_deg_:.1f} deg")
                         + f" ({r.n_effective_:.0f} effective samples per demonstration)")
            if r.suggest_:
                sp = " ".join(f"{v:+.3f}" for v in r.suggest_["start_position"])
                lines.append(f"  next demonstration: start at [{sp}] m -- {r.suggest_['why']}")
            if r.bic_:
                best = min(r.bic_, key=r.bic_.get)
                lines.append("  BIC: " + " | ".join(f"d={k} {v:.1f}{'*' if k == best else ''}"
                                                    for k, v in sorted(r.bic_.items())))
        if self.warnings_:
            lines.append("warnings:")
            lines += [f"  - {w}" for w in self.warnings_]
        return "\n".join(lines)


def describe_direction(v, signed=True):
    """``[x, y, z]`` and its angles in degrees from the world axes (unsigned axes: from the nearer end)."""
    v = unit(v)
    c = np.clip(v, -1.0, 1.0)
    ang = np.rad2deg(np.arccos(np.abs(c) if not signed else c))
    nearest = int(np.argmax(np.abs(v)))
    s = "" if not signed else ("+" if v[nearest] > 0 else "-")
    off = np.rad2deg(np.arccos(min(1.0, abs(v[nearest]))))
    return (f"[{v[0]:+.3f} {v[1]:+.3f} {v[2]:+.3f}] ({off:.1f} deg from {s}{AXIS_NAMES[nearest]}; from x/y/z: "
            f"{ang[0]:.1f}/{ang[1]:.1f}/{ang[2]:.1f} deg)")
