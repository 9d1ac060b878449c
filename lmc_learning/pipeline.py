"""Bags -> policy file: the one learning entry point behind ``lmc learn`` and the learner node's ``~/learn``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lmc_learning.lmc import LMCLearner
from lmc_learning.multiphase import learn_multiphase
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_msgs_py.demo import demo_at_centre
from lmc_learning.preprocess import LearningError
from lmc_msgs_py.policy import policy_undetermined, save_policy


@dataclass
class LearnResult:
    """What one learning run produced."""

    policy_path: Path
    summary: str
    policy: dict
    plots: list = field(default_factory=list)


def reading_summary(demos) -> str:
    """One line on what reading the bags dropped: samples with NaN/inf values and repeated messages (same
    stamp and values), in total and per topic, and wrench samples in a frame without a pose in the bag, from
    each Demo's ``meta`` (:func:`lmc_msgs_py.bags.read_demo`)."""
    def per_topic(key):
        total = {}
        for d in demos:
            for topic, n in d.meta.get(key, {}).items():
                total[topic] = total.get(topic, 0) + int(n)
        return {t: n for t, n in total.items() if n}

    parts = []
    for key, what in (("dropped_nan_by_topic", "samples with NaN/inf values"),
                      ("dropped_repeated_by_topic", "repeated messages")):
        counts = per_topic(key)
        detail = f" ({', '.join(f'{t} {n}' for t, n in counts.items())})" if counts else ""
        parts.append(f"{sum(counts.values())} {what}{detail}")
    line = f"read {len(demos)} bag(s); dropped " + " and ".join(parts)
    unknown = {}
    for d in demos:
        for frame, n in d.meta.get("dropped_unknown_frame_by_frame", {}).items():
            unknown[frame] = unknown.get(frame, 0) + int(n)
    if unknown:  # the bag reader left them out: nothing relates their frame to the world
        line += (f"; skipped {sum(unknown.values())} wrench samples in frame(s) without a pose "
                 f"({', '.join(f'{f!r} {n}' for f, n in sorted(unknown.items()))}; expected 'world' or a frame F "
                 f"whose pose the bag holds on /F_pose)")
    return line


def _count_read_drops(learner, demos):
    """Add the NaN samples the bag reader dropped to the learner's own count (it only sees what was left),
    so its summary line and the policy's ``diagnostics.dropped_nan`` count every NaN sample of the bags."""
    extra = [int(d.meta.get("dropped_nan", 0)) for d in demos]
    if any(extra):
        learner.dropped_nan_per_demo_ = [a + b for a, b in zip(learner.dropped_nan_per_demo_, extra)]
        learner.n_dropped_nan_ = int(sum(learner.dropped_nan_per_demo_))
        # the learner's own line on NaN samples (if it dropped any) gives way to the one with every sample
        kept = [w for w in learner.warnings_ if not (w.startswith("dropped ") and "with NaN values" in w)]
        learner.warnings_ = [f"dropped {learner.n_dropped_nan_} samples with NaN values (per demonstration: "
                             f"{learner.dropped_nan_per_demo_})"] + kept


def confidence_report(policy) -> dict:
    """``{"phases": [{"translation": {...}, "rotation": {...}}]}``: each LMC phase's ``confidence`` blocks
    (``n_axes``, ``p_n_axes`` per count "0".."3", ``direction_cone_deg``, ``determined``, ``suggest`` ...,
    :func:`lmc_learning.lmc.confidence_dict`), what ``lmc learn --json`` prints; a phase without them
    (a search phase) gives empty mappings."""
    phases = []
    for ph in policy.get("phases", []):
        phases.append({part: dict((ph.get(part) or {}).get("confidence") or {}) for part in ("translation", "rotation")})
    return {"phases": phases}


def learn_from_bags(bags, output, *, phases=1, pose_topic=None, wrench_topic=None, plot_dir=None,
                    stiffness=None, rot_stiffness=None, centre_of_compliance="tooltip", wrist_offset=None,
                    progress=None, **learner_params) -> LearnResult:
    """Read bags, learn an LMC policy, validate and write it (YAML, ``lmc-policy/1``).

    Parameters
    ----------
    bags : sequence of str or Path
        rosbag2 bag directories (world-frame pose topic; the wrench in world axes about the TCP, or in any
        frame whose pose the bag holds, see :func:`lmc_msgs_py.bags.read_demo`).
    output : str or Path
        Policy file to write.
    phases : int or "auto"
        1: one LMC for the whole demonstration; more: segmentation first (see ``lmc segment``).
    pose_topic, wrench_topic : str, optional
        Topic names; default: found by their suffixes ``tcp_pose`` and ``ft_wrench``.
    plot_dir : str or Path, optional
        Where to write PNGs of what was learned.
    stiffness, rot_stiffness : float, optional
        N/m and N m/rad on the non-compliant axes (LMCLearner defaults when None).
    centre_of_compliance : str or sequence of 3 floats
        The point the policy's gains and goals refer to: ``"tooltip"`` (the TCP), ``"wrist"`` or an offset
        from the TCP (m, tool frame); the demonstrations are moved there before learning
        (:func:`lmc_msgs_py.demo.demo_at_centre`) and every phase carries it.
    wrist_offset : sequence of 3 floats, optional
        TCP -> wrist, tool frame, m (default: where each bag's F/T sensor frame sits).
    progress : callable (done, total) -> None, optional
        Called after each bag is read.
    **learner_params
        Passed to :class:`~lmc_learning.lmc.LMCLearner`.
    """
    paths = expand_bag_paths(bags)
    demos = [demo_at_centre(d, centre_of_compliance, wrist_offset)
             for d in read_demos(paths, progress=progress, pose_topic=pose_topic, wrench_topic=wrench_topic)]
    if stiffness is not None:
        learner_params["stiffness"] = float(stiffness)
    if rot_stiffness is not None:
        learner_params["rot_stiffness"] = float(rot_stiffness)
    if phases not in (1, "1"):
        # the segmentation fits LMCs of candidate phases on its way: "fail" is applied to the final phases only
        fail = learner_params.get("when_unsure") == "fail"
        if fail:
            learner_params["when_unsure"] = "stiff"
        policy, summary, model = learn_multiphase(demos, phases, bags=paths, **learner_params)
        learner = None
        unsure = policy_undetermined(policy)
        if fail and unsure:
            raise LearningError(f"{', '.join(unsure)}: compliant-axis count undetermined (probabilities in the "
                                f"summary; expected one count >= the threshold) and --when-unsure fail; add "
                                f"demonstrations or choose --when-unsure stiff|compliant")
    else:
        learner = LMCLearner(**learner_params).fit(demos)
        _count_read_drops(learner, demos)
        policy = learner.to_policy(name="lmc", bags=[str(p) for p in paths])
        summary = learner.summary()
    if centre_of_compliance != "tooltip":
        centre = (centre_of_compliance if isinstance(centre_of_compliance, str)
                  else [float(v) for v in centre_of_compliance])
        for ph in policy["phases"]:
            ph["centre_of_compliance"] = centre
        offsets = sorted({tuple(round(float(v), 4) for v in d.meta.get("centre_offset_tool", (0, 0, 0)))
                          for d in demos})
        summary = (f"centre of compliance {centre} (TCP -> centre, tool frame, m: "
                   f"{'; '.join(' '.join(f'{v:+.4f}' for v in o) for o in offsets)})\n{summary}")
    summary = f"{reading_summary(demos)}\n{summary}"
    path = save_policy(policy, output)
    plots = []
    if plot_dir is not None and learner is not None:
        # matplotlib is loaded (and switched to Agg) only when figures are asked for
        from lmc_learning import plots as lmc_plots

        plots = lmc_plots.save_plots(learner, demos, plot_dir)
    return LearnResult(Path(path), summary, policy, plots)
