"""`lmc export`: the compliance frame and diagonal gains recompose the learned K and D within 1e-9
(relative), on a policy learned from recorded bags and on seeded synthetic ones; what a target cannot hold
is listed as dropped, with its size."""
import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from lmc.export import EXACT_RTOL, FRANKA_RANGES, export_phase, recompose, render
from lmc_control.compliance_frame import common_compliance_frame, eigenframe, from_column_major
from lmc_msgs_py.policy import load_policy, new_policy, save_policy, validate_policy
from lmc_msgs_py.rotations import quat_from_rotvec, quat_to_matrix

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = ("translation.stiffness", "translation.damping", "rotation.stiffness", "rotation.damping")


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), np.finfo(float).tiny)


def _blocks(policy, phase=0):
    ph = policy["phases"][phase]
    return {f"{p}.{k}": np.asarray(ph[p][k], float) for p, k in (b.split(".") for b in BLOCKS)}


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A policy learned from the two shipped valley bags (recorded from the simulator)."""
    from lmc_learning.pipeline import learn_from_bags

    out = tmp_path_factory.mktemp("export") / "valley.yaml"
    learn_from_bags([ROOT / "bags" / "valley_0", ROOT / "bags" / "valley_1"], out)
    return load_policy(out)


def _rotation(rng):
    return quat_to_matrix(quat_from_rotvec(rng.normal(size=3)))


def _synthetic(template, rng, gains=None, frames=None):
    """``template`` with its four blocks replaced by R diag(g) Rᵀ (seeded; one frame R unless ``frames``)."""
    pol = copy.deepcopy(template)
    ph = pol["phases"][0]
    R = _rotation(rng)
    gains = gains or {"translation.stiffness": rng.uniform(20, 2000, 3), "translation.damping": rng.uniform(5, 200, 3),
                      "rotation.stiffness": rng.uniform(2, 200, 3), "rotation.damping": rng.uniform(0.2, 20, 3)}
    for name, g in gains.items():
        part, kind = name.split(".")
        Rb = (frames or {}).get(name, R)
        ph[part][kind] = ((Rb * g) @ Rb.T).tolist()
        ph[part].pop("confidence", None)  # the learner's, of the replaced axes
        ph[part]["compliant_axes"] = [Rb[:, i].tolist() for i in range(3) if g[i] == 0 and kind == "stiffness"]
    ph["pitch"] = None
    return validate_policy(new_policy(pol["phases"]))


def _check_round_trip(policy, doc):
    """Every block not named in ``dropped`` recomposes within EXACT_RTOL; returns the dropped lines."""
    info = doc["lmc_export"].get("ros__parameters", doc["lmc_export"])
    back, want = recompose(yaml.safe_load(render(doc, info["target"]))), _blocks(policy)
    for name in BLOCKS:
        named = [d for d in info["dropped"] if d.startswith(name)]
        if not named:
            assert _rel(back[name], want[name]) < EXACT_RTOL, (name, _rel(back[name], want[name]))
    return info["dropped"]


@pytest.mark.parametrize("target", ["fzi", "franka"])
def test_learned_policy_round_trip(learned, target):
    doc = export_phase(learned, 0, target)
    dropped = _check_round_trip(learned, doc)
    assert any(d.startswith("damping:") for d in dropped)  # neither target takes damping gains: said so
    if target == "fzi":  # no range: K exact, including the compliant axis's zero
        back = recompose(doc)
        assert _rel(back["translation.stiffness"], _blocks(learned)["translation.stiffness"]) < EXACT_RTOL


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("target", ["fzi", "franka"])
def test_synthetic_shared_frame_round_trip_is_exact(learned, seed, target):
    rng = np.random.default_rng([16, seed])
    gains = {"translation.stiffness": rng.uniform(20, 2000, 3), "translation.damping": rng.uniform(5, 200, 3),
             "rotation.stiffness": rng.uniform(2, 200, 3), "rotation.damping": rng.uniform(0.2, 20, 3)}
    pol = _synthetic(learned, rng, gains)
    quat = quat_from_rotvec(rng.normal(size=3))
    doc = export_phase(pol, 0, target, ee_quat_xyzw=quat)
    dropped = _check_round_trip(pol, doc)
    assert [d.split(":")[0] for d in dropped] == ["damping"], dropped  # nothing else is lost
    back = recompose(doc)
    for name in BLOCKS:  # damping too: the gains under lmc_export are exact
        assert _rel(back[name], _blocks(pol)[name]) < EXACT_RTOL
    if target == "franka":
        R, p = from_column_major(doc["set_stiffness_frame"]["EE_T_K"])
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0 and not p.any()
        T = np.asarray(doc["set_stiffness_frame"]["EE_T_K"]).reshape(4, 4, order="F")
        assert list(T[3]) == [0, 0, 0, 1]  # column-major: the bottom row is entries 3, 7, 11, 15


def test_repeated_eigenvalues_take_the_axes_of_the_other_blocks(learned):
    """K with a double eigenvalue leaves the axes in its plane free: they are chosen so D is diagonal too."""
    rng = np.random.default_rng([16, 99])
    gains = {"translation.stiffness": np.array([500.0, 500.0, 40.0]), "translation.damping": np.array([30, 90, 10.0]),
             "rotation.stiffness": np.array([20.0, 20.0, 20.0]), "rotation.damping": np.array([1.0, 3.0, 2.0])}
    pol = _synthetic(learned, rng, gains)
    for target in ("fzi", "franka"):
        doc = export_phase(pol, 0, target)
        info = doc["lmc_export"].get("ros__parameters", doc["lmc_export"])
        assert max(info["residual"].values()) < EXACT_RTOL, info["residual"]


def test_blocks_with_other_eigenframes_are_reported_with_their_size(learned):
    rng = np.random.default_rng([16, 7])
    frames = {"translation.damping": _rotation(rng), "rotation.stiffness": _rotation(rng)}
    pol = _synthetic(learned, rng, frames=frames)
    pol["phases"][0]["pitch"] = 0.002
    for target in ("fzi", "franka"):
        doc = export_phase(validate_policy(pol), 0, target)
        info = doc["lmc_export"].get("ros__parameters", doc["lmc_export"])
        back, want = recompose(doc), _blocks(pol)
        for name in ("translation.damping", "rotation.stiffness"):
            line = next(d for d in info["dropped"] if d.startswith(name))
            assert "off-diagonal" in line
            # the size said is the size lost: what the target applies differs from the policy by it
            assert np.isclose(info["residual"][name], _rel(back[name], want[name]), rtol=1e-9)
            assert info["residual"][name] > 1e-3
        assert _rel(back["translation.stiffness"], want["translation.stiffness"]) < EXACT_RTOL
        assert any(d.startswith("pitch") for d in info["dropped"])


def test_franka_clips_to_the_hardware_range_and_says_so(learned):
    rng = np.random.default_rng([16, 3])
    gains = {"translation.stiffness": np.array([5000.0, 800.0, 0.0]), "translation.damping": np.array([30, 90, 10.0]),
             "rotation.stiffness": np.array([0.5, 20.0, 20.0]), "rotation.damping": np.array([1.0, 3.0, 2.0])}
    doc = export_phase(_synthetic(learned, rng, gains), 0, "franka")
    k = doc["set_cartesian_stiffness"]["cartesian_stiffness"]
    lo_t, hi_t = FRANKA_RANGES["translation"]
    lo_r, hi_r = FRANKA_RANGES["rotation"]
    assert all(lo_t <= v <= hi_t for v in k[:3]) and all(lo_r <= v <= hi_r for v in k[3:])
    clipped = [d for d in doc["lmc_export"]["dropped"] if "clipped" in d]
    assert len(clipped) == 3, clipped  # 5000 -> 3000, 0 -> 10, 0.5 -> 1


def test_eigenframe_is_right_handed_and_exact():
    rng = np.random.default_rng([16, 1])
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        K = A @ A.T
        R, k = eigenframe(K)
        assert np.linalg.det(R) > 0 and np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert _rel((R * k) @ R.T, K) < 1e-12
    R, gains, res = common_compliance_frame({"a": np.zeros((3, 3)), "b": np.eye(3)})
    assert res == {"a": 0.0, "b": 0.0}


@pytest.mark.ros
def test_fzi_file_is_a_params_file_rcl_reads(learned, tmp_path):
    """The file loads through rcl's own parameter-file parser, and the controller's node sees the gains."""
    import rclpy

    doc = export_phase(learned, 0, "fzi")
    f = tmp_path / "fzi.yaml"
    f.write_text(render(doc, "fzi"))
    ctx = rclpy.Context()
    rclpy.init(args=["x", "--ros-args", "--params-file", str(f)], context=ctx)
    try:
        node = rclpy.create_node("cartesian_compliance_controller", context=ctx,
                                 automatically_declare_parameters_from_overrides=True)
        want = doc["cartesian_compliance_controller"]["ros__parameters"]
        for axis, v in want["stiffness"].items():
            assert node.get_parameter(f"stiffness.{axis}").value == v
        assert node.get_parameter("compliance_ref_link").value == want["compliance_ref_link"]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_cli_writes_refuses_overwrite_and_bad_phases(learned, tmp_path, capsys):
    from lmc.cli import main

    pol = tmp_path / "p.yaml"
    save_policy(learned, pol)
    out = tmp_path / "fzi.yaml"
    assert main(["export", str(pol), "--to", "fzi", "-o", str(out)]) == 0
    assert "dropped: damping" in capsys.readouterr().out
    first = out.read_text()
    assert main(["export", str(pol), "--to", "franka", "-o", str(out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err and out.read_text() == first
    assert main(["export", str(pol), "--to", "franka", "-o", str(out), "--force"]) == 0
    assert "set_cartesian_stiffness" in out.read_text()
    capsys.readouterr()
    assert main(["export", str(pol), "--to", "fzi", "--phase", "3", "-o", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--phase: expected 0 to 0" in err and not (tmp_path / "x.yaml").exists()
    assert main(["export", str(tmp_path / "none.yaml"), "--to", "fzi", "-o", str(tmp_path / "y.yaml")]) == 2
    assert "no such policy file" in capsys.readouterr().err
