"""Fuzz: seeded corruptions of the shipped bags through ``lmc learn``, ``lmc segment``, ``lmc bag-info`` and
``lmc bag-info --repair`` (then ``lmc learn`` on what the repair rebuilt).

Each case copies one shipped bag to tmp, damages it (:data:`_fuzz.BAG_KINDS`: bit flips, zeroed ranges,
cuts, spliced and duplicated byte ranges, the same with the CRC32s recomputed so the damage reaches the
decoders, a damaged metadata.yaml) and runs the commands in this process (``lmc.cli.main``; a handful also
as real ``python -m lmc`` processes). The rules, for every run:

* no exception escapes ``main`` and no "Traceback" is on stderr;
* exit code 0, or a refusal (non-zero) whose stderr is exactly one line that names the bag;
* an exit-0 ``lmc learn`` wrote a policy that passes ``validate_policy``, holds only finite numbers and
  keeps its speeds, stiffness and damping within ``MOTION_BOUNDS``;
* an exit-0 ``lmc segment --json`` printed one JSON object (finite numbers only).

Outcomes are counted per corruption kind and command, printed (``pytest -s``) and written as JSON to tmp.
A failure lists each bad run with its seed, bag, corruption (exact byte offsets), command and what happened.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import _fuzz
from _fuzz import (BAG_KINDS, BAGS, Tally, corrupt_bytes, corrupt_metadata, failure_report, last_line,
                   recompute_crcs, run_cli)

SEED = 20240917
N_PER_KIND = 65
"""Corruptions per kind: 8 kinds x 65 = 520 corrupted bags."""
N_SUBPROCESS = 10
"""Corruptions run through real ``python -m lmc`` processes."""
CALL_TIMEOUT = 60.0
"""s one in-process command may take before it counts as a hang."""
WORKERS = max(1, min(2, os.cpu_count() or 1))
"""Worker processes (spawned once per module, each calling ``lmc.cli.main`` in its own process for many
cases): the cases are independent, and CI has two cores."""
MEMORY_CAP = 4 * 1024 ** 3
"""Bytes of address space one command may add (a corrupt stamp must not swap the machine to death)."""
SOURCE_BAGS = ["peg_hole_search_5", "peg_hole_search_0", "plug_socket_9", "valley_0", "peg_hole_search_8",
               "plug_socket_13", "peg_hole_search_9", "plug_socket_11", "valley_slide_0", "plug_socket_6",
               "peg_hole_search_13", "peg_hole_search_2"]
"""Shipped bags that are damaged, round robin over the cases: mostly the small ones (20-120 kB: the suite must
stay fast), one in six a valley / valley_slide bag (430 / 860 kB, 6 / 11 chunks)."""
PARTNER = {"valley_0": "valley_1", "valley_slide_0": "valley_slide_1"}
"""An intact second demonstration for ``lmc learn BAG PARTNER`` (every other case of these bags)."""
COMMANDS = ("bag-info", "learn", "segment", "repair", "learn-after-repair")

assert N_PER_KIND * len(BAG_KINDS) >= 500

_TALLY = Tally(f"bag fuzz: {N_PER_KIND} corruptions x {len(BAG_KINDS)} kinds, seed {SEED}")


def _finite_json(text):
    """One JSON object with finite numbers; returns an error text or None."""
    def refuse(c):
        raise ValueError(f"non-finite JSON constant {c}")
    try:
        obj = json.loads(text, parse_constant=refuse)
    except ValueError as exc:
        return f"stdout is not one JSON object with finite numbers ({exc}); stdout starts {text[:120]!r}"
    if not isinstance(obj, dict):
        return f"stdout JSON is a {type(obj).__name__}, not an object"
    return None


def _policy_check(path):
    """Problems of a policy file written by an exit-0 ``lmc learn`` (empty list: fine)."""
    from lmc_msgs_py.policy import PolicyError, validate_policy

    if not os.path.isfile(path):
        return [f"exit 0 but no policy file at {path}"]
    try:
        pol = yaml.safe_load(open(path, encoding="utf-8"))
    except Exception as exc:  # noqa: BLE001
        return [f"the written policy does not parse as YAML: {type(exc).__name__}: {last_line(exc)}"]
    try:
        validate_policy(pol)
    except PolicyError as exc:
        return [f"the written policy fails validate_policy: {exc}"]
    except Exception as exc:  # noqa: BLE001
        return [f"validate_policy crashed on the written policy: {type(exc).__name__}: {last_line(exc)}"]
    return _fuzz.policy_problems(pol)


def judge(res, command, bag_names, output=None):
    """(outcome, problem text or None) of one run by the rules in the module docstring."""
    if res.exc is not None:
        return "crash", f"exception escaped main: {_fuzz.exc_summary(res.exc)}"
    if "Traceback" in res.err:
        return "crash", f"'Traceback' on stderr (exit {res.rc}): {_fuzz.exc_summary(res.err)}"
    if res.rc == 0:
        if command.startswith("learn"):
            probs = _policy_check(output)
            if probs:
                return "bad_output", "exit 0 with a bad policy: " + "; ".join(probs[:5])
        if command == "segment":
            prob = _finite_json(res.out)
            if prob:
                return "bad_output", f"exit 0 but {prob}"
        return "ok", None
    lines = res.err_lines()
    if len(lines) != 1:
        return "bad_refusal", (f"exit {res.rc} with {len(lines)} stderr lines (expected exactly 1): "
                               f"{res.err[-800:]!r}")
    if not any(str(b) in lines[0] for b in bag_names):
        return "bad_refusal", f"exit {res.rc}, the stderr line does not name the bag: {lines[0][:300]!r}"
    return "refused", None


def make_case(kind, index, root):
    """Copy a shipped bag to ``root`` and damage it; returns (bag dir, source name, description)."""
    rng = np.random.default_rng([SEED, BAG_KINDS.index(kind), index])
    src = SOURCE_BAGS[index % len(SOURCE_BAGS)]
    bag = root / f"{src}_{kind}_{index}"
    shutil.copytree(BAGS / src, bag)
    if kind == "metadata":
        meta = bag / "metadata.yaml"
        new, desc = corrupt_metadata(meta.read_bytes(), rng)
        if new is None:
            meta.unlink()
        else:
            meta.write_bytes(new)
        return bag, src, desc
    mcap = bag / f"{src}.mcap"
    new, desc = corrupt_bytes(mcap.read_bytes(), kind, rng)
    mcap.write_bytes(new)
    if kind.endswith("_recrc"):
        desc += "; " + recompute_crcs(mcap)
    return bag, src, desc


def commands_for(bag, src, index, out_dir):
    """The command lines of one case, in order (the repair changes the bag, so it comes after the others)."""
    out = out_dir / f"policy_{bag.name}.yaml"
    learn = ["learn", str(bag)] + ([str(BAGS / PARTNER[src])] if src in PARTNER and index % 2 else [])
    segment_phases = "2" if index % 20 == 3 else "1"  # K=2: the EM path, 0.3-1 s
    return [("bag-info", ["bag-info", str(bag)], None),
            ("learn", learn + ["-o", str(out)], out),
            ("segment", ["segment", str(bag), "--phases", segment_phases, "--json"], None),
            ("repair", ["bag-info", str(bag), "--repair"], None),
            ("learn-after-repair", ["learn", str(bag), "-o", str(out_dir / f"repaired_{bag.name}.yaml")],
             out_dir / f"repaired_{bag.name}.yaml")]


def run_case(kind, index, root, tally, timeout=CALL_TIMEOUT):
    bag, src, desc = make_case(kind, index, root)
    repaired = False
    for command, argv, output in commands_for(bag, src, index, root):
        if command == "learn-after-repair" and not repaired:
            continue
        with _fuzz.memory_cap(MEMORY_CAP):
            res = run_cli(argv, timeout=timeout)
        names = [bag] + ([BAGS / PARTNER[src]] if src in PARTNER and len(argv) > 2 and command == "learn"
                         and str(BAGS / PARTNER[src]) in argv else [])
        outcome, problem = judge(res, command, names, output)
        if command == "repair" and res.rc == 0:
            repaired = True
        tally.add(kind, command, outcome, seconds=res.seconds, example=last_line(res.err) if res.rc else None,
                  failure=
                  None if problem is None else
                  f"seed ({SEED}, {kind}, {index}) bag {src}: {desc} -> {command} `lmc {' '.join(argv)}`: "
                  f"{problem}")
    shutil.rmtree(bag, ignore_errors=True)


def _warm():
    """Worker start: import the learning stack once, outside any per-call time limit."""
    import lmc.cli  # noqa: F401
    import lmc_learning.multiphase  # noqa: F401
    import lmc_learning.pipeline  # noqa: F401


def run_cases(kind, indices, root):
    """Run cases in this process; returns (counts {(kind, command): {outcome: n}}, failures, seconds)."""
    _warm()
    tally = Tally("")
    for index in indices:
        run_case(kind, index, Path(root), tally)
    return {k: dict(v) for k, v in tally.counts.items()}, tally.failures, dict(tally.seconds), tally.examples


@pytest.fixture(scope="module")
def pool():
    if WORKERS < 2:
        yield None
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(WORKERS, mp_context=ctx, initializer=_warm) as ex:
        yield ex


@pytest.fixture(scope="module")
def tally(tmp_path_factory):
    yield _TALLY
    out = tmp_path_factory.mktemp("fuzz_counts") / "bag_fuzz_counts.json"
    _TALLY.write_json(out)
    print("\n" + _TALLY.table() + f"\n(counts written to {out})")


@pytest.mark.slow
@pytest.mark.parametrize("kind", BAG_KINDS)
def test_corrupted_bags_in_process(kind, tmp_path, tally, pool):
    before = {c: tally.total(command=c, kind=kind) for c in COMMANDS}
    n_fail = len(tally.failures)
    chunks = [list(range(w, N_PER_KIND, WORKERS)) for w in range(WORKERS)]
    if pool is None:
        results = [run_cases(kind, chunks[0], tmp_path)]
    else:
        results = [f.result() for f in [pool.submit(run_cases, kind, c, str(tmp_path)) for c in chunks]]
    for result in results:
        tally.merge(result)
    tally.failures.sort(key=lambda f: int(f.split(", ")[2].split(")")[0]) if f.startswith("seed (") else 0)
    ran = {c: tally.total(command=c, kind=kind) - before[c] for c in COMMANDS}
    # every case went through the four commands (and a successful repair through learn once more)
    assert ran["bag-info"] == ran["learn"] == ran["segment"] == ran["repair"] == N_PER_KIND, ran
    counts = {c: dict(tally.counts[(kind, c)]) for c in COMMANDS}
    print(f"\n{kind}: " + ", ".join(f"{c} {d}" for c, d in counts.items()))
    new = tally.failures[n_fail:]
    assert not new, f"corruption kind {kind!r}: " + failure_report(new)


def _subprocess_cases():
    """(kind, index, command) of the cases run as real processes: one command each, round robin."""
    cmds = ["learn", "segment", "bag-info", "repair"]
    return [(BAG_KINDS[i % len(BAG_KINDS)], 1000 + i, cmds[i % len(cmds)]) for i in range(N_SUBPROCESS)]


def test_corrupted_bags_as_processes(tmp_path):
    """``python -m lmc ...`` on corrupted bags: exit code and stderr of the real command line."""
    failures, counts = [], {}
    env = dict(os.environ, PYTHONWARNINGS="default")
    for kind, index, command in _subprocess_cases():
        bag, src, desc = make_case(kind, index, tmp_path)
        argv = {c: a for c, a, _ in commands_for(bag, src, index, tmp_path)}[command]
        output = {c: o for c, _, o in commands_for(bag, src, index, tmp_path)}[command]
        try:
            p = subprocess.run([sys.executable, "-m", "lmc", *argv], capture_output=True, text=True,
                               timeout=120, env=env, cwd=tmp_path)
            res = _fuzz.CliResult(p.returncode, p.stdout, p.stderr, None, 0.0)
        except subprocess.TimeoutExpired:
            res = _fuzz.CliResult(None, "", "", "no answer within 120 s", 0.0)
        if res.rc is not None and res.rc < 0:
            res.exc = f"killed by signal {-res.rc}"
        outcome, problem = judge(res, command, [bag], output)
        counts.setdefault(command, {}).setdefault(outcome, 0)
        counts[command][outcome] += 1
        if problem:
            failures.append(f"seed ({SEED}, {kind}, {index}) bag {src}: {desc} -> {command} `python -m lmc "
                            f"{' '.join(argv)}`: {problem}")
    print(f"\nsubprocess bag fuzz ({N_SUBPROCESS} cases): {counts}")
    assert sum(sum(d.values()) for d in counts.values()) == N_SUBPROCESS
    assert not failures, failure_report(failures)


def test_shipped_bags_pass_uncorrupted(tmp_path):
    """The control: the source bags themselves are read, learned and segmented (exit 0) by the same harness,
    so a refusal in the fuzz is the corruption's doing."""
    tally = Tally("control")
    for i, src in enumerate(SOURCE_BAGS):
        bag = tmp_path / src
        shutil.copytree(BAGS / src, bag)
        for command, argv, output in commands_for(bag, src, 0, tmp_path)[:2]:
            res = run_cli(argv, timeout=CALL_TIMEOUT)
            outcome, problem = judge(res, command, [bag], output)
            assert outcome == "ok", \
                f"uncorrupted {src}: `lmc {' '.join(argv)}` -> {outcome}: {problem or res.err}"
