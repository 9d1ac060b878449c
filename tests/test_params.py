"""Parameters: every parameter of every node is described (what ``ros2 param describe`` shows, through the
``describe_parameters`` service), numeric ones carry a range, and rclpy refuses at set time a value out of
range or a set of a read-only parameter."""
import math

import pytest

from lmc_msgs_py.params import Param, check_table, from_rows, help_rows

pytestmark = pytest.mark.ros

# rclpy declares these on every node itself (with its own descriptors); they are not in our tables
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
NODES = {  # node name -> (executable, parameters to start it with)
    "/ptest/lmc_teacher": ("teacher", {}),
    "/ptest/recorder": ("recorder", {}),
    "/ptest/lmc_learner": ("learner", {}),
    # its driving thread waits for a sim that never comes, long enough to be described
    "/ptest/lmc_demo_driver": ("demo_driver", {"service_timeout": 600.0}),
    "/ptest/lmc_sim": ("sim", {}),
    "/ptest/executor": ("executor", {}),
}


def test_table_rules():
    check_table([Param("a", 1, "x", (0, 2)), Param("b", "s", "y"), Param("c", [1.0], "z")])
    for bad, why in ((Param("a", 1, "x"), "no range"), (Param("a", 3, "x", (0, 2)), "outside"),
                     (Param("a", "s", "x", (0, 2)), "scalar only"), (Param("a", 1.0, "", (0, 2)), "description"),
                     (Param("a", math.nan, "x", (0.0, 2.0)), "outside")):
        with pytest.raises(ValueError, match=why):
            check_table([bad])
    with pytest.raises(ValueError, match="twice"):
        check_table([Param("a", "s", "x"), Param("a", "t", "y")])
    (row,) = help_rows([Param("a", 1.0, "rate, Hz", (0.0, 5.0), read_only=True)])
    assert row == ("a", 1.0, "rate, Hz [0, 5] (read-only)")
    t = from_rows([("a", 1, "x"), ("b", "s", "y")], ranges={"a": (0, 3)}, read_only=["b"])
    assert t == [Param("a", 1, "x", (0, 3)), Param("b", "s", "y", read_only=True)]
    with pytest.raises(ValueError, match="'c' is not in the table"):
        from_rows([("a", 1, "x")], ranges={"c": (0, 1)})


@pytest.mark.parametrize("module,table", [("lmc_sim_bridge.nodes.teacher_node", "PARAMS"),
                                          ("lmc_learning.nodes.recorder_node", "PARAMS"),
                                          ("lmc_learning.nodes.learner_node", "PARAMS"),
                                          ("lmc_sim_bridge.nodes.demo_driver_node", "PARAMS"),
                                          ("lmc_sim_bridge.nodes.sim_node", "TABLE"),
                                          ("lmc_control.nodes.executor_node", "TABLE")])
def test_every_node_table_is_complete(module, table):
    """Without DDS: every numeric parameter of the node's table has a range holding its default."""
    import importlib

    check_table(getattr(importlib.import_module(module), table))


@pytest.fixture(scope="module")
def described(tmp_path_factory):
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter_client import AsyncParameterClient

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient
    from tests._helpers import wait_until

    logs = tmp_path_factory.mktemp("plogs")
    client = RosClient("params_test")
    out = {}
    try:
        with NodeGroup(log_dir=logs) as group:
            for full, (exe, params) in NODES.items():
                ns, name = full.rsplit("/", 1)
                group.start(name, exe, params, name=name, namespace=ns)
            for full in NODES:
                pc = AsyncParameterClient(client.node, full)
                assert pc.wait_for_services(timeout_sec=60), f"{full} has no parameter services"
                names = _call(pc.list_parameters(), f"list {full}").result.names
                descs = _call(pc.describe_parameters(names), f"describe {full}").descriptors
                out[full] = {"client": pc, "descriptors": {d.name: d for d in descs}}
            # set-time refusals while the nodes run: one value out of range per ranged parameter, and every
            # read-only parameter set to its own value
            for full, entry in out.items():
                entry["refused"] = {}
                pc = entry["client"]
                for d in entry["descriptors"].values():
                    if d.name in RCLPY_OWN:
                        continue
                    value = _outside(d) if (d.floating_point_range or d.integer_range) else None
                    if d.read_only:
                        value = _call(pc.get_parameters([d.name]), "get").values[0]
                        value = _python(value, ParameterType)
                    if value is None:
                        continue
                    from rclpy.parameter import Parameter

                    res = _call(pc.set_parameters([Parameter(d.name, value=value)]), f"set {d.name}")
                    after = _python(_call(pc.get_parameters([d.name]), "get").values[0], ParameterType)
                    entry["refused"][d.name] = (res.results[0].successful, res.results[0].reason, value, after)
    finally:
        client.close()
    return out


def _call(fut, what, timeout=20.0):
    from tests._helpers import wait_until

    wait_until(fut.done, timeout, what)
    return fut.result()


def _outside(d):
    if d.integer_range:
        return int(d.integer_range[0].to_value) + 1 if d.integer_range[0].to_value < 2**62 else \
            int(d.integer_range[0].from_value) - 1
    return float(d.floating_point_range[0].to_value) * 2 + 1.0


def _python(v, T):
    return {T.PARAMETER_BOOL: v.bool_value, T.PARAMETER_INTEGER: v.integer_value,
            T.PARAMETER_DOUBLE: v.double_value, T.PARAMETER_STRING: v.string_value,
            T.PARAMETER_STRING_ARRAY: list(v.string_array_value),
            T.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            T.PARAMETER_INTEGER_ARRAY: list(v.integer_array_value),
            T.PARAMETER_BOOL_ARRAY: list(v.bool_array_value)}.get(v.type)


@pytest.mark.parametrize("node", list(NODES))
def test_every_parameter_is_described_and_numeric_ones_ranged(described, node):
    from rcl_interfaces.msg import ParameterType as T

    descs = described[node]["descriptors"]
    ours = {k: d for k, d in descs.items() if k not in RCLPY_OWN}
    assert len(ours) >= 3, sorted(descs)
    for name, d in ours.items():
        assert d.description.strip(), f"{node}: {name} has no description"
        if d.type in (T.PARAMETER_INTEGER, T.PARAMETER_DOUBLE):
            assert d.integer_range or d.floating_point_range, f"{node}: {name} (numeric) has no range"
            r = (d.integer_range or d.floating_point_range)[0]
            assert r.from_value < r.to_value, (node, name)


@pytest.mark.parametrize("node", list(NODES))
def test_out_of_range_and_read_only_are_refused_at_set_time(described, node):
    refused = described[node]["refused"]
    descs = described[node]["descriptors"]
    assert refused, f"{node}: nothing to refuse (no ranged or read-only parameter)"
    for name, (ok, reason, value, after) in refused.items():
        assert not ok, f"{node}: {name} := {value!r} was accepted"
        assert name in reason and ("out of range" in reason or "read-only" in reason), reason
        if not descs[name].read_only:
            assert after != value, f"{node}: {name} took the refused value"
