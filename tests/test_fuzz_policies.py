"""Fuzz: random mutations of real learned policies through ``validate_policy``, ``load_policy`` and the
executor's configure (``ExecutorCore``, in this process; a few through a real executor node's lifecycle
``configure``).

The base policies are learned once per module by ``lmc learn`` from the shipped bags (valley_0 + valley_1 and
valley_slide_0 + valley_slide_1 with ``--phases auto``, valley_0 with one phase) plus a search policy from
the real ``SearchLearner`` (synthetic search demos, seeded), as [lmc, search] and as [search, lmc]. Each
mutation (seeded: ``(SEED, index)``) deletes keys, puts wrong types, NaN / inf / 1e300 / -1 / 0 / 10**400,
wrong shapes, huge lists, strings, nested garbage in; or damages the file's text: YAML aliases, non-UTF-8
bytes, bit flips, cuts, files over the 8 MiB limit, deep nesting, YAML tags.

The rules:

* nothing but a ``PolicyError`` (or another ``ValueError``) leaves ``validate_policy`` / ``load_policy`` /
  ``ExecutorCore(policy)``, and its message is one line; no hang (time limit per call);
* an accepted policy has only finite numbers (outside the blocks lmc-policy/1 declares free-form
  reports: ``diagnostics``, ``source``, ``hmm.selection``, ...), and speeds, stiffness, damping and
  execution settings within ``MOTION_BOUNDS`` / ``EXECUTION_BOUNDS``;
* a policy the executor accepts gives finite wrenches in its first control steps (a still TCP);
* the real executor node answers every ``configure`` (success or failure), stays alive, and is back in
  ``unconfigured`` after a refused one.
"""
from __future__ import annotations

import copy
import time
import warnings

import numpy as np
import pytest
import yaml

import _fuzz
from _fuzz import BAGS, Tally, failure_report, last_line, mutate_policy, run_cli, text_mutation

SEED = 7_2024
N_MUTATIONS = 1000
"""Mutations in process (>= 1,000): dict mutations and text/file mutations."""
TEXT_FRACTION = 0.25
"""Share of the mutations made on the file's text/bytes instead of the dict (these go through load_policy)."""
FILE_EVERY = 4
"""Every FILE_EVERY-th dict mutation is also written as YAML and read back by load_policy (the pure-Python
YAML parser takes 10-70 ms a file: all would take minutes); every dict goes through validate_policy."""
N_NODE_CONFIGURES = 20
"""Mutated policy files pushed through a real executor node's lifecycle configure."""
CALL_TIMEOUT = 20.0
"""s one validate / load / configure / step may take before it counts as a hang."""
MEMORY_CAP = 3 * 1024 ** 3
STEPS = 5
"""Control steps run with an accepted policy (a still TCP at the world's usual start)."""
SEARCH_PLAN_SAMPLES = 20
"""The search phases' ``plan.n_samples`` in the bases (the learner's 50 take ~1 s per plan: too slow here)."""


# ================================================================================================ bases

def _search_policies():
    from lmc_learning.search import SearchLearner
    from lmc_learning.search.synthetic import make_search_demos
    from lmc_msgs_py.policy import new_policy

    learner = SearchLearner(dim=2).fit(make_search_demos(3, np.random.default_rng(3)))
    lmc_phase = {"name": "approach", "kind": "lmc",
                 "translation": {"desired_direction": [0.0, 0.0, -1.0], "speed": 0.01, "compliant_axes": [],
                                 "stiffness": (500.0 * np.eye(3)).tolist(),
                                 "damping": (50.0 * np.eye(3)).tolist()},
                 "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [],
                              "stiffness": (10.0 * np.eye(3)).tolist(), "damping": np.eye(3).tolist()},
                 "pitch": None, "execution": {"timeout": 10.0}}
    search = {"name": "search", "kind": "search", "search": learner.to_dict(),
              "plan": {"method": "tshix", "n_samples": SEARCH_PLAN_SAMPLES, "seed": 0},
              "execution": {"timeout": 10.0}}
    return (new_policy([lmc_phase, search], bags=["synthetic"]),
            new_policy([copy.deepcopy(search), copy.deepcopy(lmc_phase)], bags=["synthetic"]))


def learn_bases(root):
    """name -> a real learned policy (a plain dict that passes validate_policy); policy files in ``root``."""
    from lmc_msgs_py.policy import load_policy, validate_policy

    out = {}
    for name, bags, phases in (("valley_auto", ["valley_0", "valley_1"], "auto"),
                               ("valley_slide_auto", ["valley_slide_0", "valley_slide_1"], "auto"),
                               ("valley_1phase", ["valley_0"], "1")):
        path = root / f"{name}.yaml"
        res = run_cli(["learn", *[str(BAGS / b) for b in bags], "-o", str(path), "--phases", phases], 120)
        assert res.rc == 0 and res.exc is None, f"learning the base policy {name} failed: {res.err}{res.exc}"
        out[name] = load_policy(path)
        for ph in out[name]["phases"]:  # a base must run: the executor refuses an undetermined axis count
            conf = [(ph.get(p) or {}).get("confidence") or {} for p in ("translation", "rotation")]
            if any(c.get("determined") is False for c in conf):
                ph.setdefault("execution", {})["allow_undetermined"] = 1
    out["search_second"], out["search_first"] = _search_policies()
    for name, pol in out.items():
        validate_policy(copy.deepcopy(pol))
    return out


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    return learn_bases(tmp_path_factory.mktemp("fuzz_policy_bases"))


# ================================================================================================ one case

STILL_FEEDBACK = (("tcp_pose", [0.6, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0]), ("tcp_twist", [0.0] * 3, [0.0] * 3),
                  ("ft_wrench", [0.0] * 3, [0.0] * 3))


class _Refused(Exception):
    pass


def _guarded(fn, timeout):
    """Run ``fn()`` with a time limit and a memory cap: ("ok", value) | ("refused", exc) | ("crash", text)."""
    import signal
    import traceback

    from lmc_msgs_py.policy import PolicyError

    old = signal.signal(signal.SIGALRM, _fuzz._on_alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with _fuzz.memory_cap(MEMORY_CAP):
            return "ok", fn()
    except _fuzz.Hang:
        return "crash", f"no answer within {timeout:.0f} s (hang or runaway computation)"
    except (PolicyError, ValueError) as exc:
        return "refused", exc
    except BaseException as exc:  # noqa: BLE001 -- what the fuzz looks for
        return "crash", "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _message_problem(exc):
    text = str(exc)
    if not text.strip():
        return f"{type(exc).__name__} with an empty message"
    if "\n" in text.strip():
        return f"{type(exc).__name__} message of {len(text.splitlines())} lines: {text[:300]!r}"
    return None


_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _FastDumper(_DUMPER):
    """dump_policy's YAML (no aliases, keys in order), by libyaml if there: a tool here, not under test."""

    def ignore_aliases(self, data):
        return True


def _dump(policy):
    return yaml.dump(policy, Dumper=_FastDumper, sort_keys=False, default_flow_style=None)


_BASE_TEXT = {}


def make_mutation(bases, index, with_file=None):
    """(base name, kind "dict" | "text", mutated dict or None, file bytes or None, description).

    A dict mutation gets file bytes only every FILE_EVERY-th index (or always with ``with_file=True``)."""
    from lmc_msgs_py.policy import dump_policy

    rng = np.random.default_rng([SEED, index])
    names = sorted(bases)
    name = names[index % len(names)]
    base = bases[name]
    if rng.random() < TEXT_FRACTION:
        if name not in _BASE_TEXT:
            _BASE_TEXT[name] = dump_policy(base)
        data, desc = text_mutation(_BASE_TEXT[name], rng)
        return name, "text", None, data, desc
    pol, desc = mutate_policy(base, rng)
    data = None
    if with_file or (with_file is None and index % FILE_EVERY == 0):
        try:
            data = _dump(pol).encode("utf-8", "surrogateescape")
        except Exception as exc:  # noqa: BLE001 -- not every mutated dict has a YAML form (dict path runs)
            desc += f" [no YAML form: {type(exc).__name__}]"
    return name, "dict", pol, data, desc


def _run_core(policy):
    """The executor's configure (ExecutorCore(policy)) and STEPS control steps with a still TCP."""
    from lmc_control.executor_core import ExecutorCore

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        core = ExecutorCore(policy)
        core.start(0.0)
        wrenches = []
        for k in range(1, STEPS + 1):
            now = 0.002 * k
            for topic, a, b in STILL_FEEDBACK:
                core.feed(topic, now, "world", now, a, b)
            wrenches.append(np.asarray(core.step(now), dtype=float))
    numeric = [f"{w.category.__name__}: {w.message} ({'/'.join(w.filename.split('/')[-2:])}:{w.lineno})"
               for w in caught if issubclass(w.category, RuntimeWarning)]
    return core, wrenches, numeric


def check_case(bases, index, tmp_path, tally):
    """Run one mutation through every stage; records outcomes and failures in ``tally``."""
    from lmc_msgs_py.policy import load_policy, validate_policy

    name, kind, pol, data, desc = make_mutation(bases, index)
    where = f"mutation ({SEED}, {index}) of {name} [{kind}]: {desc}"

    def fail(stage, outcome, text):
        tally.add(kind, stage, outcome, f"{where} -> {stage}: {text}")

    if pol is not None:
        outcome, val = _guarded(lambda: validate_policy(copy.deepcopy(pol)), CALL_TIMEOUT)
        if outcome == "crash":
            fail("validate_policy", "crash", f"exception escaped: {_fuzz.exc_summary(val)}")
        elif outcome == "refused" and _message_problem(val):
            fail("validate_policy", "bad_message", _message_problem(val))
        elif outcome == "ok" and _fuzz.policy_problems(pol, free_form_ok=True):
            fail("validate_policy", "accepted_bad",
                 "accepted with " + "; ".join(_fuzz.policy_problems(pol, free_form_ok=True)[:4]))
        else:
            tally.add(kind, "validate_policy", outcome)
            if outcome == "ok" and data is None:
                _check_core(copy.deepcopy(pol), kind, tally, fail)
    if data is None:
        return
    path = tmp_path / f"mutation_{index}.yaml"
    path.write_bytes(data)
    try:
        outcome, loaded = _guarded(lambda: load_policy(path), CALL_TIMEOUT)
    finally:
        path.unlink()
    if outcome == "crash":
        fail("load_policy", "crash", f"exception escaped: {_fuzz.exc_summary(loaded)}")
        return
    if outcome == "refused":
        prob = _message_problem(loaded)
        if prob:
            fail("load_policy", "bad_message", prob)
        else:
            tally.add(kind, "load_policy", "refused")
        return
    probs = _fuzz.policy_problems(loaded, free_form_ok=True)
    if probs:
        fail("load_policy", "accepted_bad", "accepted with " + "; ".join(probs[:4]))
        return
    tally.add(kind, "load_policy", "ok")
    _check_core(loaded, kind, tally, fail)


def _check_core(policy, kind, tally, fail):
    """The executor's configure and first steps with an accepted policy (a copy: the core may keep it)."""
    outcome, val = _guarded(lambda: _run_core(policy), CALL_TIMEOUT)
    if outcome == "crash":
        fail("ExecutorCore", "crash", f"exception escaped configure/step: {_fuzz.exc_summary(val)}")
    elif outcome == "refused" and _message_problem(val):
        fail("ExecutorCore", "bad_message", _message_problem(val))
    elif outcome == "ok":
        core, wrenches, numeric = val
        bad = [k for k, w in enumerate(wrenches) if w.shape != (6,) or not np.all(np.isfinite(w))]
        if bad:
            fail("ExecutorCore", "bad_output", f"step {bad[0] + 1} commanded {wrenches[bad[0]].tolist()} "
                                                f"(state {core.state!r})")
        elif numeric:
            # an accepted policy holds a value the executor cannot compute with (NaN, overflow)
            fail("ExecutorCore", "numeric_warning", "accepted, then configure/steps warned: " + "; ".join(
                sorted(set(numeric))[:3]))
        else:
            tally.add(kind, "ExecutorCore", "ok")
    else:
        tally.add(kind, "ExecutorCore", "refused")


# ================================================================================================ tests

def test_bases_pass_every_stage(bases, tmp_path):
    """The control: the unmutated bases load, configure and step cleanly."""
    from lmc_msgs_py.policy import dump_policy, load_policy

    for name, pol in bases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(dump_policy(pol))
        loaded = load_policy(path)
        assert not _fuzz.policy_problems(loaded), (name, _fuzz.policy_problems(loaded))
        outcome, val = _guarded(lambda: _run_core(loaded), CALL_TIMEOUT)
        assert outcome == "ok", f"base {name}: {val}"
        assert all(np.all(np.isfinite(w)) for w in val[1]), name
        assert not val[2], f"base {name} warns in the executor: {val[2]}"


@pytest.mark.slow
def test_policy_mutations_in_process(bases, tmp_path, tmp_path_factory):
    tally = Tally(f"policy fuzz: {N_MUTATIONS} mutations, seed {SEED}")
    t0 = time.perf_counter()
    for index in range(N_MUTATIONS):
        check_case(bases, index, tmp_path, tally)
    seconds = time.perf_counter() - t0
    out = tmp_path_factory.mktemp("fuzz_counts") / "policy_fuzz_counts.json"
    tally.write_json(out)
    print("\n" + tally.table() + f"\n{seconds:.1f} s; counts written to {out}")
    # every mutation went through validate_policy (dicts) or load_policy (texts); a share of the dicts both
    n_text = tally.total(command="load_policy", kind="text")
    n_dict = tally.total(command="validate_policy", kind="dict")
    assert n_text + n_dict == N_MUTATIONS, (n_text, n_dict)
    assert tally.total(command="load_policy", kind="dict") >= n_dict // FILE_EVERY - 10
    accepted = sum(d.get("ok", 0) for (k, stage), d in tally.counts.items() if stage in ("validate_policy",
                                                                                           "load_policy"))
    print(f"{accepted} mutated policies accepted (validate_policy or load_policy); "
          f"{tally.total(command='ExecutorCore')} through ExecutorCore")
    assert not tally.failures, failure_report(tally.failures, 30)


# ------------------------------------------------------------------------------- the real executor node

def _select_for_node(bases, tmp_path, n, scan_text=300):
    """Mutations for the node, written to files: first one of each kind of exception ExecutorCore raises on
    a policy the validator accepted (up to half of ``n``: the node must refuse those, not die), then
    alternately ones load_policy accepts and refuses. Dict mutations are classified on the dict (fast), the
    text mutations among the first ``scan_text`` through load_policy."""
    from lmc_msgs_py.policy import load_policy, validate_policy

    core, accepted, refused = {}, [], []
    for index in range(N_MUTATIONS):
        name, kind, pol, data, desc = make_mutation(bases, index, with_file=False)
        if kind == "text":
            if index >= scan_text or len(data) > 2_000_000:
                continue
            path = tmp_path / f"probe_{index}.yaml"
            path.write_bytes(data)
            outcome, policy = _guarded(lambda: load_policy(path), CALL_TIMEOUT)
            path.unlink()
        else:
            outcome, policy = _guarded(lambda: validate_policy(copy.deepcopy(pol)), CALL_TIMEOUT)
        if outcome != "ok":
            refused.append(index)
            continue
        outcome, val = _guarded(lambda: _run_core(copy.deepcopy(policy)), CALL_TIMEOUT)
        if outcome == "ok":
            accepted.append(index)
        else:
            err = _fuzz.exc_summary(val) if outcome == "crash" else f"{type(val).__name__}: {val}"
            core.setdefault(err.split(":")[0], index)
    picked = list(core.values())[:n // 2]
    rest = [i for pair in zip(accepted, refused) for i in pair]
    out = []
    for index in picked + [i for i in rest if i not in picked]:
        if len(out) == n:
            break
        name, kind, pol, data, desc = make_mutation(bases, index, with_file=True)
        if data is None:
            continue
        path = tmp_path / f"node_mutation_{index}.yaml"
        path.write_bytes(data)
        out.append((index, name, kind, desc, path))
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_policy_mutations_through_executor_node(bases, tmp_path):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    from lmc.procs import NodeGroup
    from lmc.ros_client import RosClient

    cases = _select_for_node(bases, tmp_path, N_NODE_CONFIGURES)
    assert len(cases) == N_NODE_CONFIGURES, f"only {len(cases)} mutations selected"
    failures, outcomes = [], {"configured": 0, "refused": 0}
    logs = tmp_path / "logs"
    client = RosClient("fuzz_policy_probe")
    group = NodeGroup(log_dir=logs)
    starts = 0

    def start():
        nonlocal starts
        starts += 1
        group.start(f"executor{starts}", "executor", {"policy": str(cases[0][4])}, name="executor")
        _fuzz.wait_service(client, ChangeState, "/executor/change_state", 30.0, check=group.check_alive)

    try:
        start()
        for index, name, kind, desc, path in cases:
            where = f"mutation ({SEED}, {index}) of {name} [{kind}]: {desc}"
            try:
                client.set_params("/executor", {"policy": str(path)}, 10.0)
                configure = Transition(id=Transition.TRANSITION_CONFIGURE)
                res = _fuzz.ros_call(client, ChangeState, "/executor/change_state",
                                     ChangeState.Request(transition=configure), 15.0)
                label = _fuzz.ros_call(client, GetState, "/executor/get_state", GetState.Request(),
                                       10.0).current_state.label
                if res.success:
                    outcomes["configured"] += 1
                    if label != "inactive":
                        failures.append(f"{where}: configure succeeded but the state is {label!r}")
                    back = _fuzz.ros_call(client, ChangeState, "/executor/change_state",
                                          ChangeState.Request(transition=Transition(
                                              id=Transition.TRANSITION_CLEANUP)), 15.0)
                    if not back.success:
                        failures.append(f"{where}: cleanup after configure refused")
                else:
                    outcomes["refused"] += 1
                    if label != "unconfigured":
                        failures.append(f"{where}: configure refused but the state is {label!r}")
                group.check_alive()
            except Exception as exc:  # noqa: BLE001 -- a dead or mute node: name the input, restart
                dead = [k for k, p in group.procs.items() if p.poll() is not None]
                tail = ""
                for k in dead:
                    tail = (logs / f"{k}.log").read_text()[-1500:]
                failures.append(f"{where}: executor node {'died' if dead else 'did not answer'} "
                                f"({type(exc).__name__}: {last_line(exc)})"
                                + (f" log tail: {tail}" if tail else ""))
                group.stop()
                start()
        for log in logs.glob("*.log"):
            text = log.read_text()
            if "Traceback" in text:
                at = text.index("Traceback")
                failures.append(f"'Traceback' in the executor log {log.name}: ...{text[at:at + 1500]}")
    finally:
        group.stop()
        client.close()
    print(f"\nexecutor node configure fuzz: {outcomes}, {starts} node start(s)")
    assert sum(outcomes.values()) + len([f for f in failures if "died" in f or "did not answer" in f]) \
        >= len(cases)
    assert not failures, failure_report(failures, 25)
