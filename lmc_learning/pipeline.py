"""Bags -> policy file: the one learning entry point behind ``lmc learn`` and the learner node's ``~/learn``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lmc_learning.lmc import LMCLearner
from lmc_learning.multiphase import learn_multiphase
from lmc_msgs_py.bags import expand_bag_paths, read_demos
from lmc_msgs_py.policy import save_policy


@dataclass
class LearnResult:
    """What one learning run produced."""

    policy_path: Path
    summary: str
    policy: dict
    plots: list = field(default_factory=list)


def learn_from_bags(bags, output, *, phases=1, pose_topic=None, wrench_topic=None, plot_dir=None,
                    stiffness=None, rot_stiffness=None, **learner_params) -> LearnResult:
    """Read bags, learn an LMC policy, validate and write it (YAML, ``lmc-policy/1``).

    Parameters
    ----------
    bags : sequence of str or Path
        rosbag2 bag directories (world-frame pose and wrench topics).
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
    **learner_params
        Passed to :class:`~lmc_learning.lmc.LMCLearner`.
    """
    paths = expand_bag_paths(bags)
    demos = read_demos(paths, pose_topic=pose_topic, wrench_topic=wrench_topic)
    if stiffness is not None:
        learner_params["stiffness"] = float(stiffness)
    if rot_stiffness is not None:
        learner_params["rot_stiffness"] = float(rot_stiffness)
    if phases not in (1, "1"):
        policy, summary, model = learn_multiphase(demos, phases, bags=paths, **learner_params)
        learner = None
    else:
        learner = LMCLearner(**learner_params).fit(demos)
        policy = learner.to_policy(name="lmc", bags=[str(p) for p in paths])
        summary = learner.summary()
    path = save_policy(policy, output)
    plots = []
    if plot_dir is not None and learner is not None:
        # matplotlib is loaded (and switched to Agg) only when figures are asked for
        from lmc_learning import plots as lmc_plots

        plots = lmc_plots.save_plots(learner, demos, plot_dir)
    return LearnResult(Path(path), summary, policy, plots)
