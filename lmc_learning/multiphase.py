"""Multi-phase learning: segment demonstrations with the AR-HMM, then one LMC per phase.

Pipeline (pure numpy, no rclpy)::

    demos --check topics--> active window (idle start/end cut) --select_n_phases / fit--> Viterbi labels
          --min-duration clean-up--> phases with the same LMC mapped to one policy phase --> segments
          --slice per phase--> one LMCLearner per phase --> lmc-policy/1 with an ``hmm:`` block

``--phases auto`` is decided by one information criterion (:func:`lmc_learning.hmm.select_n_phases`): fit
``K = k_max``, then merge the pair of phases whose pooled force-to-motion law is best while the BIC on the
effective sample count does not get worse (``criterion["merged"]`` / ``["stop"]`` record each decision);
``--phases K`` fits exactly K.

* :func:`segment_demos` — labels and segments of every demo (same phase id = same phase in every demo);
* :func:`segment_bags` — the same for bags, in the JSON form of ``lmc segment --json``;
* :func:`learn_multiphase` — the multi-phase policy behind ``lmc learn --phases K|auto``.

Why the extra steps around the AR-HMM (``lmc_learning.hmm``):

* *Active window.* Before the teacher starts and after it lets go the tool stands still (or coasts to a
  stop with no push); such stretches carry no force-to-motion law of the task and would become a phase of
  their own. Samples before the first and after the last model-rate step that moves (faster than
  ``idle_speed`` and ``idle_fraction`` of the median speed, and by more than the pose noise explains) are
  left out of the fit and then given to the first / last segment.
* *Minimum duration.* Viterbi runs shorter than ``min_segment_s`` are given to the longer neighbour (a
  compliant phase of the task lasts longer than 0.2 s; shorter runs are flicker at boundaries).
* *Same LMC, same phase.* Phases whose dynamics *and LMCs* are indistinguishable are one phase of the
  task. On the simulator's demos the dynamics alone keep apart what one LMC serves (the teacher's push varies in
  magnitude, so the constant velocity of eq. 6.1 does; and the two plates' contact laws differ by friction):
  two phases whose learned translational desired directions are within ``lmc_merge_deg`` (or both absent)
  are merged and EM is rerun from the merged responsibilities (:meth:`InputDrivenARHMM.merged
  <lmc_learning.hmm.InputDrivenARHMM.merged>`, the refit :func:`lmc_learning.hmm.merge_phases` uses).
"""
from __future__ import annotations

import warnings

import numpy as np

from lmc_learning.hmm import (MAX_PHASES, HMMConvergenceWarning, InputDrivenARHMM, SequenceData, block_factor,
                              contact_fractions, demo_features, effective_samples, segments, select_n_phases)
from lmc_learning.hmm.contact import fit_contact_model, force_slice
from lmc_learning.hmm.online import mean_transition_matrix
from lmc_learning.lmc import LMCLearner
from lmc_learning.preprocess import DemoError, LearningError
from lmc_learning.segment_plots import save_segment_plots
from lmc_msgs_py.bags import expand_bag_paths, read_demo
from lmc_msgs_py.demo import Demo
from lmc_msgs_py.policy import new_policy, to_plain

__all__ = ["SegmentationError", "check_phases", "check_topic_sets", "slice_demo", "active_window", "segment_demos",
           "segment_bags", "learn_multiphase", "DEFAULTS"]

#: Segmentation settings (see the module docstring); override any of them through ``seg_params``.
DEFAULTS = {
    "k_max": 6,              # --phases auto starts from K = k_max (capped by what the data supports)
    "min_segment_s": 0.2,    # s; shorter Viterbi runs are absorbed; shorter segments skipped for LMCs
    "idle_speed": 0.005,     # m/s; slower leading / trailing samples are outside the active window
    "idle_fraction": 0.5,    # ... and so are those slower than this fraction of the demo's median speed
    "lmc_merge_deg": 40.0,   # deg: merge phases whose LMC directions agree this well (None: off; see docs)
    "lmc_merge_refit": False,  # False: keep the HMM, map its phases to LMC phases; True: rerun EM merged
    "n_restarts": 3,
    "lmc_lead_in_s": 0.4,    # s of each later segment's entry also given to its policy LMC (learn_multiphase)
    "contact": False,        # True: phases mostly in contact and mostly free are never merged (docs)
    "criterion": "bic",      # information criterion of the number of phases and of every merge ('aic')
    "input_gain": "shared",  # one force -> motion gain for all phases: the arm's, not the task's (see docs)
    "ridge": 0.1,            # on the force gain; 0.03..0.3 reach every boundary on the sim and synthetic demos
}


#: how ``criterion["merged"]`` / ``["stop"]`` records decide (selection.pair_test); printed into the JSON
_RULE = {
    "bic": "merge phases i, j when statistic = 2 (log L_separate - log L_pooled) / tau <= dof * ln(n_eff) "
           "(bic_pooled <= bic_separate); tau = autocorrelation time of the residuals, n_eff = N / tau",
    "aic": "merge phases i, j when statistic = 2 (log L_separate - log L_pooled) / tau <= 2 dof "
           "(aic_pooled <= aic_separate); tau = autocorrelation time of the residuals",
}


class SegmentationError(LearningError):
    """Segmentation cannot proceed (bad phase count, mismatched bags, an empty phase); says why."""


# ------------------------------------------------------------------------------------------- checks
def _counts(demos, rate_hz=50.0):
    """Transitions per demo at the model rate, and the text used in error messages."""
    n = []
    for d in demos:
        f = block_factor(np.asarray(d.t, float), rate_hz)
        n.append(max(0, -(-len(d.t) // f) - 1))
    text = ", ".join(f"{d.name or f'demo[{i}]'}: {len(d.t)} samples = {k} transitions at {rate_hz:g} Hz"
                     for i, (d, k) in enumerate(zip(demos, n)))
    return n, text


def check_phases(phases, demos=None, rate_hz=50.0):
    """Validate a phase count: an int 1..10 or ``"auto"``.

    Parameters
    ----------
    phases : int or str
    demos : sequence of Demo, optional
        When given, messages state the sample counts and how many phases they support.

    Returns
    -------
    int or "auto"

    Raises
    ------
    SegmentationError
    """
    support = ""
    max_k = MAX_PHASES
    if demos is not None:
        n, text = _counts(demos, rate_hz)
        per = InputDrivenARHMM(n_phases=1).per_phase_min_samples()
        max_k = min(MAX_PHASES, sum(n) // per)
        support = (f" (the demos have {sum(n)} transitions: {text}; at {per} transitions per phase they "
                   f"support at most {max_k} phase(s))")
    if isinstance(phases, str):
        if phases.strip().lower() == "auto":
            return "auto"
        try:
            phases = int(phases)
        except ValueError:
            raise SegmentationError(f"phases: expected an integer 1..{MAX_PHASES} or 'auto', got "
                                    f"{phases!r}{support}") from None
    if isinstance(phases, bool) or not isinstance(phases, (int, np.integer)):
        raise SegmentationError(f"phases: expected an integer 1..{MAX_PHASES} or 'auto', got {phases!r}")
    if not 1 <= phases <= MAX_PHASES:
        raise SegmentationError(f"phases: expected an integer 1..{MAX_PHASES} or 'auto', got "
                                f"{phases}{support}")
    if demos is not None and phases > max_k:
        raise SegmentationError(f"phases={phases}: more phases than the data can support{support}")
    return int(phases)


def check_topic_sets(demos):
    """All demos must come from the same pose and wrench topics (``Demo.meta['topics']`` of bags).

    Raises
    ------
    SegmentationError
        Naming every demo and its topics, when they differ.
    """
    sets = {}
    for i, d in enumerate(demos):
        topics = (d.meta or {}).get("topics")
        if topics:
            key = tuple(sorted((k, v) for k, v in topics.items() if k in ("pose", "wrench") and v))
            sets.setdefault(key, []).append(d.name or f"demo[{i}]")
    if len(sets) > 1:
        parts = "; ".join(f"{', '.join(names)}: {', '.join(f'{k}={v}' for k, v in key)}"
                          for key, names in sets.items())
        raise SegmentationError(f"demonstrations with different topic sets cannot be segmented together: {parts}")


def slice_demo(demo, t_start, t_end, t_zero=True):
    """The samples of ``demo`` with ``t_start <= t < t_end`` (``t <= t_end`` at the demo's end).

    Parameters
    ----------
    demo : Demo
    t_start, t_end : float
        s, in the demo's own time.
    t_zero : bool
        Shift ``t`` so the slice starts at 0 (its own t); ``meta['t_offset']`` keeps the shift (s).

    Returns
    -------
    Demo
    """
    t = np.asarray(demo.t, float)
    keep = (t >= t_start) & ((t < t_end) | (t_end >= t[-1]))
    off = float(t[keep][0]) if t_zero and keep.any() else 0.0
    pick = lambda a: None if a is None else np.asarray(a)[keep]  # noqa: E731
    meta = dict(demo.meta or {})
    meta.update({"t_offset": off, "parent": demo.name, "t_start": float(t_start), "t_end": float(t_end)})
    return Demo(t=t[keep] - off, position_world=demo.position_world[keep], quat_xyzw=demo.quat_xyzw[keep],
                force_world=demo.force_world[keep], torque_world=demo.torque_world[keep],
                intent_world=pick(demo.intent_world), phase=pick(demo.phase),
                name=f"{demo.name}[{t_start:.3f}:{t_end:.3f}]", meta=meta)


# ---------------------------------------------------------------------------------------- helpers
def _white_noise_std(x):
    """Std of white measurement noise per axis of a sampled signal, robust to the motion in it.

    From second differences at the source rate (``x_{t+1} - 2 x_t + x_{t-1}`` has variance ``6 σ²`` for white
    noise, while a smooth or slowly wandering motion adds little to it), by their median absolute deviation.

    Parameters
    ----------
    x : array, shape (n, d)

    Returns
    -------
    sigma : array, shape (d,)
        Same unit as ``x``; zeros with fewer than 3 samples.
    """
    if len(x) < 3:
        return np.zeros(x.shape[1])
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(6.0)


# χ²_3 quantile at 1 - 1e-3: a still tool's displacement (3 axes of pose noise) exceeds it once in 1000 steps
_CHI2_3_999 = 16.27


def active_window(demo, idle_speed, rate_hz, idle_fraction=0.0, idle_angular_speed=None, baseline_s=0.1):
    """The moving part of a demonstration: from the first to the last model-rate step that moves.

    A step moves when (a) its speed exceeds ``max(idle_speed, idle_fraction * median moving speed)`` or its
    angular speed exceeds ``max(idle_angular_speed, idle_fraction * median moving angular speed)``, and
    (b) the displacement over ``baseline_s`` around it is larger than the pose noise explains: with the
    white noise ``σ`` per axis (:func:`_white_noise_std`) and ``c_a, c_b`` samples in the blocks at the
    baseline's ends, ``Σ_axes Δ² / (σ² (1/c_a + 1/c_b)) > χ²_3(0.999)``. The relative part of (a) cuts the
    coast after the teacher lets go (the tool rolls out at a fraction of the task's speed, pushed by nobody:
    it shows no intention) as well as the standstill; (b) keeps noisy poses of a still tool (a short last
    block, a low source rate) from extending the window, whatever the noise level.

    Parameters
    ----------
    demo : Demo
        World frame.
    idle_speed : float
        m/s; a step of the TCP position slower than this does not move.
    rate_hz : float or None
        Model rate the steps are taken at (block means, as :func:`lmc_learning.hmm.demo_features`).
    idle_fraction : float
        Relative threshold, a fraction of the median speed of the steps above ``idle_speed``.
    idle_angular_speed : float or None
        rad/s, the same for the rotation (rotation vector from the first pose); None: rotation is not
        looked at (the segmentation passes it when its state includes rotation).
    baseline_s : float
        s, the span of the noise test (b), centred on the step.

    Returns
    -------
    t_first, t_last : float
        s, in the demo's own time; the whole demo when fewer than 3 model-rate samples or nothing moves.
    """
    s, _, t = demo_features(demo, state=("position", "rotation"), rate_hz=rate_hz)
    if len(t) < 3:
        return float(demo.t[0]), float(demo.t[-1])
    raw, _, _ = demo_features(demo, state=("position", "rotation"), rate_hz=None)
    f = block_factor(np.asarray(demo.t, float), rate_hz)
    counts = np.diff(np.append(np.arange(0, len(demo.t), f), len(demo.t))).astype(float)
    dt = np.diff(t)
    n_step = len(dt)
    half = max(1, int(round(0.5 * baseline_s / float(np.median(dt)))))
    lo = np.clip(np.arange(n_step) - half, 0, n_step)      # blocks at the baseline's ends (2 half + 1 steps)
    hi = np.clip(np.arange(n_step) + 1 + half, 0, n_step)
    moving = np.zeros(n_step, bool)
    parts = [(slice(0, 3), idle_speed)] + ([] if idle_angular_speed is None else [(slice(3, 6), idle_angular_speed)])
    for cols, floor in parts:
        part = s[:, cols]
        speed = np.linalg.norm(np.diff(part, axis=0), axis=1) / dt
        fast = speed[speed > floor]
        thr = max(floor, idle_fraction * float(np.median(fast))) if len(fast) else floor
        var = _white_noise_std(raw[:, cols]) ** 2
        disp = part[hi] - part[lo]
        noise = var[None, :] * (1.0 / counts[lo] + 1.0 / counts[hi])[:, None]
        z2 = np.sum(disp ** 2 / np.where(noise > 0, noise, 1.0), axis=1)
        beyond_noise = np.where(np.all(noise > 0, axis=1), z2 > _CHI2_3_999, np.any(disp != 0, axis=1))
        moving |= (speed > thr) & beyond_noise
    moving = np.flatnonzero(moving)
    if len(moving) == 0:
        return float(demo.t[0]), float(demo.t[-1])
    return float(t[moving[0]]), float(t[moving[-1] + 1])


def _clip_segments(segs, window):
    """Segments cut to the active window (those outside dropped), for learning LMCs from them."""
    out = []
    for sg in segs:
        a, b = max(sg["t_start"], window[0]), min(sg["t_end"], window[1])
        if b > a:
            out.append({**sg, "t_start": a, "t_end": b})
    return out


def _clean_runs(segs, min_s):
    """Give runs shorter than ``min_s`` to their longer neighbour until none is left (or one run)."""
    segs = [dict(s) for s in segs]
    while len(segs) > 1:
        durs = [s["t_end"] - s["t_start"] for s in segs]
        i = int(np.argmin(durs))
        if durs[i] >= min_s:
            break
        if i == 0:
            j = 1
        elif i == len(segs) - 1:
            j = i - 1
        else:
            j = i - 1 if durs[i - 1] >= durs[i + 1] else i + 1
        if j < i:
            segs[j]["t_end"] = segs[i]["t_end"]
        else:
            segs[j]["t_start"] = segs[i]["t_start"]
        del segs[i]
        out = [segs[0]]
        for s in segs[1:]:
            if s["phase"] == out[-1]["phase"]:
                out[-1]["t_end"] = s["t_end"]
            else:
                out.append(s)
        segs = out
    return segs


def _labels_from_segments(segs, t):
    lab = np.empty(len(t), dtype=int)
    for s in segs:
        lab[(t >= s["t_start"]) | (s is segs[0])] = s["phase"]
    return lab


def _first_appearance(segs, k):
    """Phase ids 0..k-1 ordered by their first segment, demo after demo (absent ones last, in id order)."""
    seen = []
    for sg_d in segs:
        for sg in sg_d:
            if sg["phase"] not in seen:
                seen.append(sg["phase"])
    return seen + [p for p in range(k) if p not in seen]


def _learn_phase_lmcs(demos, segs_per_demo, k, min_s, learner_params, strict=True, lead_in_s=0.0):
    """One LMCLearner per phase id 0..k-1 from that phase's segments; returns (learners, used, skipped).

    ``lead_in_s`` > 0 also gives each segment's LMC the ``lead_in_s`` seconds before it (not before the demo's
    start): how the tool entered the phase (see :func:`learn_multiphase`).
    """
    learners, used, skipped = [], [], []
    for ph in range(k):
        parts, u, sk = [], [], []
        for d, segs in zip(demos, segs_per_demo):
            for s in segs:
                if s["phase"] != ph:
                    continue
                rec = {"demo": d.name, "t_start": round(float(s["t_start"]), 4),
                       "t_end": round(float(s["t_end"]), 4)}
                if s["t_end"] - s["t_start"] < min_s:
                    sk.append(rec)
                    continue
                t0 = max(float(d.t[0]), s["t_start"] - lead_in_s) if lead_in_s > 0 else s["t_start"]
                part = slice_demo(d, t0, s["t_end"])
                if t0 < s["t_start"]:
                    rec["lead_in_from"] = round(float(t0), 4)
                if not _moves(part, learner_params):
                    sk.append({**rec, "reason": "no motion"})
                    continue
                parts.append(part)
                u.append(rec)
        if not parts:
            if strict:
                raise SegmentationError(
                    f"phase {ph}: no usable samples (no segment of at least {min_s:g} s in any demo; "
                    f"skipped: {sk or 'none found'}); use fewer phases")
            learners.append(None)
        else:
            try:
                learners.append(LMCLearner(**learner_params).fit(parts))
            except DemoError as exc:
                if strict:
                    raise SegmentationError(f"phase {ph}: {exc}") from None
                learners.append(None)
        used.append(u)
        skipped.append(sk)
    return learners, used, skipped


def _moves(demo, learner_params):
    """Does the segment translate or turn enough for an LMC (LMCLearner's min_travel_m / min_rotation_deg)?"""
    defaults = LMCLearner().get_params()
    travel_min = float(learner_params.get("min_travel_m", defaults["min_travel_m"]))
    turn_min = np.deg2rad(float(learner_params.get("min_rotation_deg", defaults["min_rotation_deg"])))
    s, _, _ = demo_features(demo, state=("position", "rotation"), rate_hz=50.0)
    step = np.diff(s, axis=0)
    travel = float(np.linalg.norm(step[:, :3], axis=1).sum())
    turn = float(np.linalg.norm(step[:, 3:], axis=1).sum())
    return travel >= travel_min or turn >= turn_min


def _direction(learner):
    if learner is None:
        return None
    d = learner.translation_.desired_direction_
    return None if d is None else np.asarray(d, float)


def _policy_contact(model, active, phase_map, k, contact):
    """Per policy phase (0..k-1): mostly in contact? (None if ``contact`` is off or no force input.)"""
    if not contact:
        return None
    frac = contact_fractions(model, [model.features(d)[1] for d in active])
    if frac is None:
        return None
    g = model.train_gamma_
    pm = np.asarray(phase_map if phase_map is not None else range(model.n_phases_))
    mass = np.array([g[:, pm == p].sum() for p in range(k)])
    hit = np.array([(g[:, pm == p].sum(0) * frac[pm == p]).sum() for p in range(k)])
    return list(hit / np.maximum(mass, 1e-12) > 0.5)


def _lmc_groups(learners, max_deg, contact=None):
    """Union of phases whose translational desired directions agree within ``max_deg`` (or both lack one).

    ``contact`` (per phase, bool): phases with different contact states are never joined.
    """
    k = len(learners)
    parent = list(range(k))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    cos_min = np.cos(np.deg2rad(max_deg))
    for i in range(k):
        for j in range(i + 1, k):
            di, dj = _direction(learners[i]), _direction(learners[j])
            if contact is not None and contact[i] != contact[j]:
                same = False
            elif learners[i] is None or learners[j] is None:
                same = True  # a phase with no usable LMC serves nothing on its own
            elif di is None and dj is None:
                same = True
            elif di is None or dj is None:
                same = False
            else:
                same = float(di @ dj) >= cos_min
            if same:
                parent[find(j)] = find(i)
    roots = sorted({find(i) for i in range(k)})
    return [[i for i in range(k) if find(i) == r] for r in roots]


# ------------------------------------------------------------------------------------ segmentation
def segment_demos(demos, phases="auto", transitions="input", seed=0, learner_params=None, **seg_params):
    """Segment demonstrations into phases shared by all of them.

    Parameters
    ----------
    demos : sequence of Demo
        World frame, SI units, from the same topics.
    phases : int or "auto"
        K (1..10), or ``"auto"``: ``K = k_max`` merged down by the information criterion
        (:func:`lmc_learning.hmm.select_n_phases`).
    transitions : {'input', 'state', 'fixed'}
    seed : int
        Seeds EM's k-means restarts.
    learner_params : dict, optional
        For the per-phase LMCs used by the LMC merge (see :class:`LMCLearner`).
    **seg_params
        Override :data:`DEFAULTS` (``k_max``, ``min_segment_s``, ``idle_speed``, ``lmc_merge_deg`` (None: no
        LMC merge), ``n_restarts``, ``criterion``, ``contact``) or pass further
        :class:`~lmc_learning.hmm.InputDrivenARHMM` arguments.

    Returns
    -------
    dict
        ``model`` (fitted InputDrivenARHMM), ``n_phases``, ``segments`` (per demo, list of ``{"phase",
        "t_start", "t_end"}`` in the demo's t, s), ``labels`` (per demo, array (n,)), ``windows`` (active
        window per demo, s), ``criterion`` (plain dict: how K was chosen — ``rule``, ``tau``, ``n_eff``,
        ``merged`` and ``stop`` with each pair's statistic, threshold and BICs —, convergence, warnings),
        ``learners`` (per phase LMCLearner or None), ``used`` / ``skipped`` (segment records per phase).
    """
    demos = list(demos)
    if not demos:
        raise SegmentationError("no demonstrations given")
    for i, d in enumerate(demos):
        if not isinstance(d, Demo):
            raise SegmentationError(f"demonstration {i} is not a Demo (got {type(d).__name__})")
    check_topic_sets(demos)
    opts = {**DEFAULTS, **seg_params}
    k_max, min_s = int(opts.pop("k_max")), float(opts.pop("min_segment_s"))
    idle, merge_deg = opts.pop("idle_speed"), opts.pop("lmc_merge_deg")
    opts_refit = opts.pop("lmc_merge_refit")
    lead_in = float(opts.pop("lmc_lead_in_s"))
    idle_frac = float(opts.pop("idle_fraction"))
    contact = bool(opts.pop("contact"))
    crit_name = opts.pop("criterion")
    hmm_kw = {"transitions": transitions, "random_state": seed, **opts}
    rate = hmm_kw.get("rate_hz", 50.0)
    learner_params = dict(learner_params or {})

    idle_ang = 0.1 if "rotation" in tuple(hmm_kw.get("state", ("position",))) else None  # rad/s
    windows = [active_window(d, idle, rate, idle_frac, idle_ang) if idle else (float(d.t[0]), float(d.t[-1]))
               for d in demos]
    active = [slice_demo(d, *w, t_zero=False) for d, w in zip(demos, windows)]

    def clip(segs):  # LMCs learn from the active window only (the idle ends show no intention)
        return [_clip_segments(sg, w) for sg, w in zip(segs, windows)]
    k_req = check_phases(phases, active, rate if rate else 50.0)
    caught = []
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", HMMConvergenceWarning)
        if k_req == "auto":
            per = InputDrivenARHMM(n_phases=1).per_phase_min_samples()
            n_tr = sum(_counts(active, rate)[0])
            k_hi = max(1, min(k_max, MAX_PHASES, n_tr // per))
            model = select_n_phases(active, k_max=k_hi, criterion=crit_name, contact=contact, **hmm_kw)
            sel = model.selection_
            criterion = {"name": sel["criterion"], "convention": sel["convention"], "start": sel["start"],
                         "k_range": [1, k_hi], "k_start": sel["k_start"], "k_best": sel["k_best"],
                         "scores": {str(k): v for k, v in sel["scores"].items()},
                         "tau": sel["tau"], "n_eff": sel["n_eff"], "merged": sel["merged"], "stop": sel["stop"],
                         "rule": _RULE[crit_name], "contact": contact,
                         "skipped": {str(k): v for k, v in sel["skipped"].items()},
                         "converged_per_k": {str(k): v for k, v in sel["converged"].items()}}
        else:
            model = InputDrivenARHMM(n_phases=k_req, **hmm_kw).fit(active)
            criterion = {"name": "fixed", "k_requested": k_req}

        def label(model, pmap=None):
            segs, labs = [], []
            for d, a, w in zip(demos, active, windows):
                raw = model.predict(a)
                if pmap is not None:
                    raw = np.asarray(pmap)[raw]
                sg = _clean_runs(segments(raw, a.t), min_s)
                sg[0]["t_start"], sg[-1]["t_end"] = float(d.t[0]), float(d.t[-1])
                segs.append(sg)
                labs.append(_labels_from_segments(sg, np.asarray(d.t, float)))
            return segs, labs

        segs, labs = label(model)
        lmc_merges = []
        phase_map = None

        def n_pol():
            return model.n_phases_ if phase_map is None else max(phase_map) + 1

        refit = bool(opts_refit)
        strict = k_req != "auto"
        learners, used, skipped = _learn_phase_lmcs(demos, clip(segs), model.n_phases_, min_s, learner_params,
                                                    strict=False)
        if k_req == "auto":
            for _ in range(MAX_PHASES):
                k = n_pol()
                alive = [p for p in range(k) if learners[p] is not None]
                if not alive:
                    break
                in_contact = _policy_contact(model, active, phase_map, k, contact)
                if merge_deg is None:
                    groups = [[p] for p in alive]
                else:
                    groups = _lmc_groups([learners[p] for p in alive], merge_deg,
                                         None if in_contact is None else [in_contact[p] for p in alive])
                    groups = [[alive[i] for i in g] for g in groups]
                dead = [p for p in range(k) if learners[p] is None]
                present = {sg["phase"] for sg_d in segs for sg in sg_d}
                for p in dead:
                    if p in present:
                        # the criterion kept it apart and it has segments; that no LMC could be learned from
                        # them (too little motion for LMCLearner's thresholds) does not erase its boundaries
                        groups.append([p])
                        continue
                    # no segment left after the minimum-duration clean-up: join its most frequent neighbour
                    votes = np.zeros(len(groups))
                    where = {q: gi for gi, g in enumerate(groups) for q in g
                             if in_contact is None or in_contact[q] == in_contact[p]}  # the contact rule holds too
                    for sg in segs:
                        for a, b in zip(sg[:-1], sg[1:]):
                            for x, y in ((a, b), (b, a)):
                                if x["phase"] == p and y["phase"] in where:
                                    votes[where[y["phase"]]] += 1
                    gi = int(np.argmax(votes)) if votes.any() else 0
                    groups[gi] = sorted(groups[gi] + [p])
                groups.sort(key=min)
                if len(groups) == k:
                    break
                lmc_merges.append({"groups": groups, "k_before": int(k)})
                if refit:
                    refitted = model.merged(groups, active, random_state=seed)
                    refitted.selection_ = dict(getattr(model, "selection_", {}) or {})
                    model = refitted
                    segs, labs = label(model)
                else:  # keep the HMM; map its phases onto the merged ones
                    mapping = {p: gi for gi, g in enumerate(groups) for p in g}
                    phase_map = [mapping[p] for p in (phase_map or range(k))]
                    segs, labs = label(model, phase_map)
                learners, used, skipped = _learn_phase_lmcs(demos, clip(segs), n_pol(), min_s,
                                                            learner_params, strict=False)
        # policy phases in the teacher's order (the executor's runner and its left-to-right filter rely on
        # it): the HMM numbers its phases by first appearance on the raw Viterbi path, and the minimum-duration
        # clean-up or the LMC merge can move a later phase to the front (with contact=True the free descent
        # came out as phase 1 after the plate slide's phase 0)
        old_of_new = _first_appearance(segs, n_pol())
        if old_of_new != list(range(n_pol())):
            new_of_old = {o: n for n, o in enumerate(old_of_new)}
            phase_map = [new_of_old[p] for p in (phase_map if phase_map is not None else range(n_pol()))]
            segs = [[{**sg, "phase": new_of_old[sg["phase"]]} for sg in sg_d] for sg_d in segs]
            labs = [np.asarray([new_of_old[int(v)] for v in lab_d], dtype=int) for lab_d in labs]
            learners, used, skipped = ([xs[o] for o in old_of_new] for xs in (learners, used, skipped))
        if strict:
            learners, used, skipped = _learn_phase_lmcs(demos, clip(segs), n_pol(), min_s, learner_params,
                                                        strict=True)
        caught = [str(w.message) for w in rec if issubclass(w.category, HMMConvergenceWarning)]
    converged = bool(model.converged_)
    if not converged:
        msg = (f"EM did not converge for the final K={model.n_phases_} model (log-likelihood "
               f"{model.log_likelihood_:.1f}); the segmentation may be unreliable")
        warnings.warn(msg, HMMConvergenceWarning, stacklevel=2)
        caught.append(msg)
    k_final = n_pol()
    tau = getattr(model, "tau_", None)
    if tau is None:  # a fixed K: the effective sample count of its own residuals, for the record
        feats = [model.features(d) for d in active]
        tau = effective_samples(model, SequenceData([f[0] for f in feats], [f[1] for f in feats]))["tau"]
    tau = float(tau)
    phase_map = list(range(model.n_phases_)) if phase_map is None else [int(p) for p in phase_map]
    criterion.update({"n_phases": int(k_final), "n_hmm_phases": int(model.n_phases_),
                      "phase_map": phase_map, "lmc_merges": lmc_merges, "converged": converged,
                      "log_likelihood": float(model.log_likelihood_), "n_samples": int(model.n_samples_),
                      "bic": float(model.bic(active)), "aic": float(model.aic(active)),
                      "tau": tau, "bic_effective": float(model.bic(active, tau=tau)),
                      "transitions": transitions, "seed": int(seed), "warnings": caught,
                      "min_segment_s": min_s, "idle_speed": idle, "lmc_merge_deg": merge_deg,
                      "lmc_lead_in_s": lead_in})
    return {"model": model, "n_phases": int(k_final), "phase_map": phase_map, "segments": segs, "labels": labs,
            "windows": windows, "criterion": criterion, "learners": learners, "used": used,
            "skipped": skipped, "active": active}


def segment_bags(bags, phases="auto", transitions="input", seed=0, pose_topic=None, wrench_topic=None,
                 plot_dir=None, return_details=False, progress=None, **seg_params):
    """Segment bags; the result of ``lmc segment --json``.

    Parameters
    ----------
    bags : sequence of str or Path
        rosbag2 directories (a folder of bags counts as its bags).
    phases, transitions, seed, **seg_params
        As :func:`segment_demos`.
    pose_topic, wrench_topic : str, optional
        Default: the topics ending in ``tcp_pose`` / ``ft_wrench``.
    plot_dir : str or Path, optional
        Write one PNG per bag there (:mod:`lmc_learning.segment_plots`).
    return_details : bool
        Also return the :func:`segment_demos` dict (and the plot paths under ``"plots"``).
    progress : callable (done, total) -> None, optional
        Called after each step: each bag read, the segmentation, the plots (``len(bags) + 2`` steps).

    Returns
    -------
    dict
        ``{"bags": {BAG_PATH: [{"phase": int, "t_start": s, "t_end": s}, ...]}, "n_phases": K,
        "criterion": {...}}``; times in s from the bag's first pose message; ``criterion["converged"]``
        is False (and a warning issued) when EM did not converge.
    """
    paths = expand_bag_paths(bags)
    if not paths:
        raise SegmentationError("no bags given")
    total = len(paths) + 2
    tick = progress or (lambda done, n: None)
    demos = []
    for p in paths:
        demos.append(read_demo(p, pose_topic=pose_topic, wrench_topic=wrench_topic))
        tick(len(demos), total)
    res = segment_demos(demos, phases=phases, transitions=transitions, seed=seed, **seg_params)
    tick(total - 1, total)
    out = {"bags": {str(p): [{"phase": int(s["phase"]), "t_start": float(s["t_start"]),
                              "t_end": float(s["t_end"])} for s in sg]
                    for p, sg in zip(paths, res["segments"])},
           "n_phases": int(res["n_phases"]),
           "criterion": res["criterion"]}
    out = to_plain(out)
    if plot_dir is not None:
        res["plots"] = save_segment_plots(res["model"], demos, res["segments"], plot_dir)
    tick(total, total)
    return (out, res) if return_details else out


# -------------------------------------------------------------------------------------- learning
def execution_blocks(model, active, tau, phase_to_policy):
    """What the executor's phase filter needs beyond the model: the ``hmm.contact`` block (or None) and the
    ``hmm.online`` fields ``evidence``, ``order``, ``transitions``, ``transition_matrix``.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted to ``active`` (uses ``train_gamma_``).
    active : sequence of Demo
        The demonstrations of the fit, in its order.
    tau : float
        Autocorrelation time of the fit's residuals (transitions per independent sample).
    phase_to_policy : list of int

    Returns
    -------
    contact : dict or None
        :func:`lmc_learning.hmm.contact.fit_contact_model` of the training transitions; None without a force
        input.
    online : dict
        With a contact block: contact evidence, left-to-right order, eq. 6.2 averaged over the demos
        (:func:`lmc_learning.hmm.online.mean_transition_matrix`); without: the thesis' filter.
    """
    feats = [model.features(d) for d in active]
    gamma = model.train_gamma_
    matrix = mean_transition_matrix(model, [f[0] for f in feats], [f[1] for f in feats], gamma)
    fs = force_slice(tuple(model.inputs))
    contact = None
    if fs is not None:
        forces = np.concatenate([f[1][:-1, fs] for f in feats])
        contact = fit_contact_model(forces, gamma, tau=tau)
    online = {"evidence": "contact" if contact is not None else "motion",
              "order": "left_to_right" if contact is not None else "free",
              "transitions": "mean" if contact is not None else "input",
              "transition_matrix": matrix.tolist(), "phase_to_policy": [int(p) for p in phase_to_policy]}
    return contact, online


def learn_multiphase(demos, phases, bags=(), transitions="input", seed=0, seg_params=None, **learner_params):
    """Segment, then learn one LMC per phase; build a multi-phase ``lmc-policy/1`` dict.

    Each phase's LMC learns from its segments inside the active window (not from the idle ends or the coast
    after the teacher let go) and, for every segment that does not start the demo, also from the
    ``lmc_lead_in_s`` seconds before it (``DEFAULTS``, 0.4 s): how the tool entered the phase. In
    valley_slide the demos reach the bottom from the left and from the right plate; only those entries
    show that the bottom slide must stay compliant across the V and keep pressing into it. The reported
    segment boundaries are not moved; ``diagnostics.segments[*].lead_in_from`` records the lead-in.

    Parameters
    ----------
    demos : sequence of Demo
    phases : int or "auto"
    bags : sequence of str or Path
        Recorded in ``source.bags``.
    transitions : {'input', 'state', 'fixed'}
    seed : int
    seg_params : dict, optional
        Segmentation settings (see :func:`segment_demos`).
    **learner_params
        Passed to every phase's :class:`~lmc_learning.lmc.LMCLearner`.

    Returns
    -------
    policy : dict
        ``phases[i]`` (name ``"phase{i}"``, diagnostics with the segment times) for HMM phase i, and
        ``hmm`` = ``model.to_dict()`` plus ``online`` (what the executor's filter needs) and ``selection``.
    summary : str
    model : InputDrivenARHMM
    """
    res = segment_demos(demos, phases=phases, transitions=transitions, seed=seed,
                        learner_params=learner_params, **(seg_params or {}))
    model = res["model"]
    clipped = [_clip_segments(sg, w) for sg, w in zip(res["segments"], res["windows"])]
    learners, used, skipped = _learn_phase_lmcs(list(demos), clipped, res["n_phases"],
                                                res["criterion"]["min_segment_s"], learner_params, strict=True,
                                                lead_in_s=res["criterion"]["lmc_lead_in_s"])
    phase_dicts = []
    for i, (ln, u, sk) in enumerate(zip(learners, used, skipped)):
        ph = ln.to_phase_dict(f"phase{i}")
        ph["diagnostics"].update({"hmm_phase": i, "segments": u, "skipped_segments": sk,
                                  "duration_s": float(sum(r["t_end"] - r["t_start"] for r in u))})
        phase_dicts.append(ph)
    hmm_block = model.to_dict()
    contact_block, execution = execution_blocks(model, res["active"], res["criterion"]["tau"], res["phase_map"])
    if contact_block is not None:
        hmm_block["contact"] = contact_block
    hmm_block["online"] = {
        "filter": "OnlinePhaseFilter(InputDrivenARHMM.from_dict(hmm))",
        "rate_hz": hmm_block["rate_hz"],
        "state_features": list(model.state), "input_features": list(model.inputs),
        "frames": "world; position m, rotation rad (rotation vector from the first pose), force N, torque N m",
        "update": "block means over 1/rate_hz of the pose and wrench stream; update(s_prev, s, a) with a "
                  "the input block at s_prev; active phase = argmax alpha",
        "select": "policy phase = phase_to_policy[argmax alpha] (or argmax of alpha summed per policy phase)",
        **execution,
    }
    crit = res["criterion"]
    hmm_block["selection"] = {k: v for k, v in crit.items() if k != "warnings"}
    hmm_block["warnings"] = list(crit["warnings"])
    policy = new_policy(phase_dicts, bags=bags, hmm=hmm_block)
    lines = [f"multi-phase LMC: {res['n_phases']} phase(s) ({model.n_phases_} HMM phases) from {len(res['segments'])} demonstration(s), "
             f"transitions={transitions}, K chosen by {crit['name']}"
             + ("" if crit["converged"] else " (EM DID NOT CONVERGE)")]
    for d, sg in zip(demos, res["segments"]):
        lines.append(f"  {d.name}: " + "  ".join(f"[{s['phase']}] {s['t_start']:.2f}-{s['t_end']:.2f} s"
                                                 for s in sg))
    for i, ln in enumerate(learners):
        lines.append(f"--- phase{i} ({len(used[i])} segment(s), {len(skipped[i])} skipped) ---")
        lines.append(ln.summary())
    for w in crit["warnings"]:
        lines.append(f"warning: {w}")
    return policy, "\n".join(lines), model
