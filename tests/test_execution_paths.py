"""The in-process benchmark trial and the real nodes (sim + executor over loopback DDS, lockstep) run the same
code: one start, same outcome, final pose within 2 mm."""
import numpy as np
import pytest

from lmc_learning.lmc import LMCLearner
from lmc_msgs_py.policy import save_policy
from lmc_sim_bridge.teacher import run_demo_inprocess
from lmc_sim_bridge.worlds import get_world

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def valley_policy(tmp_path_factory):
    demos = [run_demo_inprocess("valley", i, seed=5) for i in range(2)]
    policy = LMCLearner().fit(demos).to_policy(name="valley")
    path = save_policy(policy, tmp_path_factory.mktemp("pol") / "valley.yaml")
    return policy, path


def test_in_process_trial_matches_the_nodes(valley_policy, tmp_path):
    from lmc.execute import execute_over_dds
    from lmc.bench.trials import run_trial

    policy, path = valley_policy
    spec = get_world("valley")
    start = np.asarray(spec.start.center) + [0.025, 0.005, 0.0]
    quat = np.asarray(spec.start.quat_xyzw, float)
    local = run_trial("valley", policy, start, quat, max_time=15.0)
    [remote] = execute_over_dds(path, "valley", [(start, quat)], max_time=15.0, log_dir=tmp_path, progress=False)
    assert local.success and remote["success"], (local, remote)
    assert local.reason == remote["reason"] == "stalled"
    assert np.linalg.norm(np.asarray(local.final_position) - remote["final_position"]) < 0.002
    assert abs(local.time - remote["time"]) < 0.5
