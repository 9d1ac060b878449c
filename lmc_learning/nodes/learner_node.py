"""``lmc-learner``: bags -> policy file on request.

``~/learn`` (std_srvs/Trigger) reads the bags named by the ``bags`` parameter, learns, writes ``output`` and
answers with success and the human summary (or the error). The work runs in a reentrant callback group on
a multi-threaded executor, so the node keeps answering (parameters, other services) while it learns, and a
second ``~/learn`` meanwhile is answered at once: refused, "already learning". The path
of each new policy is published on ``learner/policy`` (std_msgs/String, transient local: late joiners get it).
"""
from __future__ import annotations

import threading

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lmc_msgs_py import names
from lmc_msgs_py.params import Param, declare_from_table, help_rows
from lmc_msgs_py.ros_main import run_node

PARAMS = [  # every one is read at each ~/learn, so none is read-only
    Param("bags", [""], "bag directories to learn from"),
    Param("output", "policy.yaml", "policy file to write"),
    Param("phases", "1", "number of phases: 1, K or auto"),
    Param("stiffness", 500.0, "N/m on the non-compliant translational axes", (0.0, 1e6)),
    Param("rot_stiffness", 20.0, "N m/rad on the non-compliant rotational axes", (0.0, 1e5)),
    Param("pose_topic", "", "pose topic in the bags (default: the one ending in tcp_pose)"),
    Param("wrench_topic", "", "wrench topic in the bags (default: the one ending in ft_wrench)"),
    Param("plot_dir", "", "write PNGs of what was learned here (empty: no plots)"),
]


class LearnerNode(Node):
    def __init__(self):
        super().__init__("lmc_learner")
        declare_from_table(self, PARAMS)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.policy_pub = self.create_publisher(String, names.LEARNER_POLICY, latched)
        self.busy = threading.Lock()
        # reentrant: a second request runs beside the first and meets the busy lock (in a mutually exclusive
        # group it would wait its turn, then learn again)
        self.create_service(Trigger, names.SRV_LEARN, self.on_learn, callback_group=ReentrantCallbackGroup())

    def on_learn(self, request, response):
        if not self.busy.acquire(blocking=False):
            response.success, response.message = False, "already learning; try again when it has finished"
            return response
        try:
            # imported at the first request: the learning stack (scipy) takes seconds to import, and the node
            # should be up (and `lmc-learner --help` answer) at once
            from lmc_learning.errors import user_error_types
            from lmc_learning.phase_count import parse_phase_count
            from lmc_learning.pipeline import learn_from_bags

            p = {q.name: self.get_parameter(q.name).value for q in PARAMS}
            bags = [b for b in p["bags"] if b]
            if not bags:
                raise ValueError("bags: parameter is empty; expected one or more bag directories")
            phases = parse_phase_count(p["phases"], "phases")
            result = learn_from_bags(bags, p["output"], phases=phases, pose_topic=p["pose_topic"] or None,
                                     wrench_topic=p["wrench_topic"] or None, plot_dir=p["plot_dir"] or None,
                                     stiffness=p["stiffness"], rot_stiffness=p["rot_stiffness"])
        except Exception as exc:  # the answer carries the reason; the node lives on
            known = isinstance(exc, user_error_types())
            self.get_logger().error(f"learning failed: {exc}" if known else f"learning failed: {exc!r}")
            response.success, response.message = False, f"{type(exc).__name__}: {exc}"
            return response
        finally:
            self.busy.release()
        self.policy_pub.publish(String(data=str(result.policy_path)))
        response.success = True
        response.message = f"wrote {result.policy_path}\n{result.summary}"
        self.get_logger().info(f"wrote {result.policy_path}")
        return response


def main(args=None):
    return run_node(LearnerNode, "lmc-learner", __doc__.strip(), help_rows(PARAMS), args=args,
                    executor="multi")


if __name__ == "__main__":
    raise SystemExit(main())
