"""Shared pieces of the fuzz suite (tests/test_fuzz_*.py, benchmarks/fuzz_counts.py).

Everything here is seeded: a case is named by ``(seed, kind, index)`` and rebuilt from it, so a failure
message is enough to replay the exact input. No ROS import at module level.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import resource
import signal
import sys
import traceback
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / "bags"


# ================================================================================================ outcomes

class Tally:
    """Outcome counts per (kind, command) and the failures with their exact inputs."""

    def __init__(self, title):
        self.title = title
        self.counts = defaultdict(lambda: defaultdict(int))
        self.failures = []
        self.seconds = defaultdict(float)
        self.examples = {}

    def add(self, kind, command, outcome, failure=None, seconds=0.0, example=None):
        self.counts[(kind, command)][outcome] += 1
        self.seconds[command] += seconds
        if example and (kind, command, outcome) not in self.examples:
            self.examples[(kind, command, outcome)] = str(example)[:400]
        if failure is not None:
            self.failures.append(failure)

    def merge(self, result):
        """Add a worker's ``(counts, failures, seconds, examples)`` (what ``run_cases`` returns)."""
        counts, failures, seconds, examples = result
        for k, v in examples.items():
            self.examples.setdefault(k, v)
        for (k, c), d in counts.items():
            for outcome, n in d.items():
                self.counts[(k, c)][outcome] += n
        for c, sec in seconds.items():
            self.seconds[c] += sec
        self.failures += failures

    def total(self, command=None, kind=None):
        return sum(n for (k, c), d in self.counts.items() for n in d.values()
                   if (command is None or c == command) and (kind is None or k == kind))

    def as_dict(self):
        return {"title": self.title,
                "counts": {f"{k} | {c}": dict(d) for (k, c), d in sorted(self.counts.items())},
                "seconds_per_command": {c: round(s, 2) for c, s in sorted(self.seconds.items())},
                "examples": {" | ".join(k): v for k, v in sorted(self.examples.items())},
                "failures": self.failures}

    def table(self):
        outcomes = sorted({o for d in self.counts.values() for o in d})
        w_k = max([len(k) for k, _ in self.counts] + [4])
        w_c = max([len(c) for _, c in self.counts] + [7])
        head = f"{'kind':<{w_k}}  {'command':<{w_c}}  "
        lines = [self.title, head + "  ".join(f"{o:>9}" for o in outcomes)]
        for (k, c), d in sorted(self.counts.items()):
            lines.append(f"{k:<{w_k}}  {c:<{w_c}}  " + "  ".join(f"{d.get(o, 0):>9}" for o in outcomes))
        lines.append(f"{'total':<{w_k}}  {'':<{w_c}}  "
                     + "  ".join(f"{sum(d.get(o, 0) for d in self.counts.values()):>9}" for o in outcomes))
        if self.seconds:
            lines.append("seconds per command: "
                         + ", ".join(f"{c} {s:.1f}" for c, s in sorted(self.seconds.items())))
        return "\n".join(lines)

    def write_json(self, path):
        Path(path).write_text(json.dumps(self.as_dict(), indent=1, default=str))
        return path

    def failure_report(self, limit=25):
        return failure_report(self.failures, limit)


def failure_report(failures, limit=25):
    """The failures for an assertion message: grouped by what happened (the text after the input's ``->``,
    numbers masked), each group with its count and its first example in full; at most ``limit`` groups."""
    import re

    groups = {}
    for f in failures:
        what = f.rsplit(" -> ", 1)[-1] if " -> " in f else f
        what = re.sub(r"`[^`]*`", "", what.split(" (raised at")[0])
        what = re.sub(r"/tmp/\S+", "<tmp>", what)
        key = re.sub(r"\d+(\.\d+)?(e[+-]?\d+)?", "#", what)[:200]
        groups.setdefault(key, []).append(f)
    lines = [f"{len(failures)} failure(s) of {len(groups)} kind(s):"]
    for key, fs in list(groups.items())[:limit]:
        lines.append(f"  - {len(fs)}x: {fs[0]}")
    if len(groups) > limit:
        lines.append(f"  ... and {len(groups) - limit} more kind(s)")
    return "\n".join(lines)


# ============================================================================================ in-process CLI

class Hang(BaseException):
    """Raised by the alarm in a call that ran past its time limit (a BaseException: no ``except Exception``
    in the code under test can swallow it)."""


def _on_alarm(signum, frame):
    raise Hang()


class CliResult:
    def __init__(self, rc, out, err, exc, seconds):
        self.rc, self.out, self.err, self.exc, self.seconds = rc, out, err, exc, seconds

    def err_lines(self):
        return [ln for ln in self.err.splitlines() if ln.strip()]


@contextlib.contextmanager
def memory_cap(extra_bytes):
    """Cap the address space at the current size + ``extra_bytes`` (a corrupt stamp must not make a test
    machine swap to death: the allocation fails with MemoryError instead, which the fuzz counts)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    try:
        with open("/proc/self/statm") as f:
            vm = int(f.read().split()[0]) * resource.getpagesize()
    except OSError:
        yield
        return
    cap = vm + int(extra_bytes)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _warning_to_stderr(message, category, filename, lineno, file=None, line=None):
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def run_cli(argv, timeout=30.0):
    """``lmc.cli.main(argv)`` in this process: exit code, stdout, stderr, and the traceback text of an
    exception that escaped main (None if none did). Warnings show as in a fresh process."""
    import time

    from lmc.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    t0 = time.perf_counter()
    rc, exc = None, None
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            warnings.simplefilter("default")
            # as in a process of its own: a warning is a line on stderr (not pytest's record)
            warnings.showwarning = _warning_to_stderr
            try:
                rc = main(list(argv))
            except SystemExit as e:  # argparse; not a traceback, but its code counts
                rc = e.code if isinstance(e.code, int) else 1
    except Hang:
        exc = f"no answer within {timeout:.0f} s (hang or runaway computation)"
    except BaseException as e:  # noqa: BLE001 -- what the fuzz is looking for
        exc = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return CliResult(rc, out.getvalue(), err.getvalue(), exc, time.perf_counter() - t0)


def exc_summary(tb_text, limit=300):
    """'Type: message (raised at pkg/module.py:N in func, called from ...)' from a traceback's text: the
    innermost frames in the project's code (not the tests), so the lead sees where to look."""
    import re

    frames = re.findall(r'File "([^"]+)", line (\d+), in (\S+)', str(tb_text))
    ours = []  # (path from the package root, line, function): the checkout's or an installed copy's
    for f, n, fn in frames:
        m = re.search(r"/((?:lmc|lmc_msgs_py|lmc_learning|lmc_control|lmc_sim_bridge)/.*)$", f)
        if m and "/tests/" not in f:
            ours.append((m.group(1), n, fn))
    where = ", called from ".join(f"{f}:{n} in {fn}" for f, n, fn in ours[::-1][:3])
    return last_line(tb_text, limit) + (f" (raised at {where})" if where else "")


def last_line(text, limit=300):
    lines = [ln for ln in str(text).strip().splitlines() if ln.strip()]
    return (lines[-1] if lines else "")[:limit]


# ============================================================================================ bag corruption

BAG_KINDS = ("bitflip", "zero_range", "cut", "splice", "duplicate", "bitflip_recrc", "zero_range_recrc",
             "metadata")
"""Corruption kinds. ``*_recrc``: the CRC32s are recomputed afterwards (a bag that is intact on disk but holds
wrong bytes, e.g. from a writer bug), so the damage gets past the CRC check to the decoders and the sample
checks. ``metadata``: metadata.yaml is damaged instead of the MCAP file."""


def _span(rng, n, max_len=4096):
    length = int(min(n, max(1, round(2 ** rng.uniform(0, math.log2(max_len))))))
    start = int(rng.integers(0, max(1, n - length + 1)))
    return start, length


def corrupt_bytes(data: bytes, kind: str, rng):
    """One seeded corruption of ``data``; returns (new bytes, description with the exact offsets)."""
    buf = bytearray(data)
    n = len(buf)
    base = kind.replace("_recrc", "")
    if base == "bitflip":
        k = int(rng.integers(1, 9))
        bits = sorted(int(b) for b in rng.integers(0, 8 * n, k))
        for b in bits:
            buf[b // 8] ^= 1 << (b % 8)
        return bytes(buf), f"flipped bits {bits} (byte offsets {[b // 8 for b in bits]})"
    if base == "zero_range":
        s, L = _span(rng, n)
        buf[s:s + L] = bytes(L)
        return bytes(buf), f"zeroed bytes [{s}:{s + L}]"
    if base == "cut":
        at = int(rng.integers(0, n))
        return bytes(buf[:at]), f"cut to {at} of {n} bytes"
    if base == "splice":
        s, L = _span(rng, n)
        d = int(rng.integers(0, max(1, n - L + 1)))
        buf[d:d + L] = data[s:s + L]
        return bytes(buf), f"overwrote [{d}:{d + L}] with a copy of [{s}:{s + L}]"
    if base == "duplicate":
        s, L = _span(rng, n)
        d = int(rng.integers(0, n + 1))
        return bytes(buf[:d]) + data[s:s + L] + bytes(buf[d:]), f"inserted a copy of [{s}:{s + L}] at {d}"
    raise ValueError(kind)


def corrupt_metadata(text: bytes, rng):
    """A damaged metadata.yaml; returns (bytes or None for "deleted", description)."""
    choice = int(rng.integers(0, 7))
    lines = text.split(b"\n")
    if choice == 0:
        return None, "metadata.yaml deleted"
    if choice == 1:
        return corrupt_bytes(text, "bitflip", rng)
    if choice == 2:
        return corrupt_bytes(text, "cut", rng)
    if choice == 3:
        i = int(rng.integers(0, len(lines)))
        return b"\n".join(lines[:i] + lines[i + 1:]), f"metadata.yaml line {i} removed ({lines[i][:60]!r})"
    if choice == 4:  # a number replaced
        idx = [i for i, ln in enumerate(lines) if any(c.isdigit() for c in ln.decode(errors="replace"))]
        i = int(rng.choice(idx))
        val = [b"-1", b"0", b"99999999999999999999999", b".nan", b"-.inf", b"1e308", b"'x'", b"[]", b"{}"][
            int(rng.integers(0, 9))]
        key, sep, _ = lines[i].partition(b":")
        new = key + b": " + val if sep else val
        lines[i] = new
        return b"\n".join(lines), f"metadata.yaml line {i} set to {new[:80]!r}"
    if choice == 5:
        i = int(rng.integers(0, len(lines)))
        return b"\n".join(lines[:i] + [lines[i]] * 2 + lines[i + 1:]), f"metadata.yaml line {i} duplicated"
    garbage = bytes(rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8))
    return garbage, f"metadata.yaml replaced by {len(garbage)} random bytes (seeded)"


def recompute_crcs(mcap):
    """Give a corrupted MCAP file valid CRC32s again, if its framing still allows; returns a note."""
    from lmc_msgs_py.mcap_crc import add_crcs

    try:
        add_crcs(mcap)
        return "CRC32s recomputed"
    except Exception as exc:  # noqa: BLE001 -- framing broken: the damage stays visible to the CRC check
        return f"CRC32s not recomputable ({type(exc).__name__})"


# ================================================================================================ numbers

FREE_FORM = ("diagnostics", "source", "selection", "warnings", "log_likelihood")
"""The blocks lmc-policy/1 declares free-form reports (``lmc_msgs_py.policy._FREE_FORM``): not read by the
executor, not held to finiteness."""


def walk_numbers(node, where="", skip=()):
    """(path, value) for every int/float (bools excluded) in nested dicts/lists, outside keys in ``skip``."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k in skip:
                continue
            yield from walk_numbers(v, f"{where}.{k}" if where else str(k), skip)
    elif isinstance(node, (list, tuple)):
        for i, v in enumerate(node):
            yield from walk_numbers(v, f"{where}[{i}]", skip)
    elif isinstance(node, (int, float, np.integer, np.floating)) and not isinstance(node, (bool, np.bool_)):
        yield where, node


def policy_problems(policy, free_form_ok=False):
    """What is wrong with an accepted policy dict by the issue's rules: non-finite numbers (anywhere, or
    outside :data:`FREE_FORM` blocks with ``free_form_ok``), speeds / stiffness / damping outside
    ``MOTION_BOUNDS``, execution values outside ``EXECUTION_BOUNDS``.

    Returns a list of strings (empty: fine)."""
    from lmc_msgs_py.policy import EXECUTION_BOUNDS, MOTION_BOUNDS

    bad = []
    for where, v in walk_numbers(policy, skip=FREE_FORM if free_form_ok else ()):
        try:
            finite = math.isfinite(v)
        except OverflowError:  # an int too large for a float
            finite = False
        if not finite:
            bad.append(f"{where} = {v!r} (not finite)")
    for i, ph in enumerate(policy.get("phases") or []):
        if not isinstance(ph, dict):
            continue
        for part, bounds in MOTION_BOUNDS.items():
            blk = ph.get(part)
            if ph.get("kind", "lmc") != "lmc" or not isinstance(blk, dict):
                continue
            sp = blk.get("speed")
            if not isinstance(sp, (int, float)) or isinstance(sp, bool) or not 0 <= sp <= bounds["speed"]:
                bad.append(f"phases[{i}].{part}.speed = {sp!r} outside [0, {bounds['speed']:.4g}]")
            for key in ("stiffness", "damping"):
                try:
                    m = np.asarray(blk.get(key), dtype=float)
                    top = float(np.linalg.eigvalsh((m + m.T) / 2).max()) if m.shape == (3, 3) else math.nan
                except (TypeError, ValueError, np.linalg.LinAlgError):
                    top = math.nan
                if not top <= bounds[key]:
                    bad.append(f"phases[{i}].{part}.{key}: largest eigenvalue {top:.4g} > {bounds[key]:.4g}")
        execution = ph.get("execution") if isinstance(ph.get("execution"), dict) else {}
        for key, value in execution.items():
            if key in EXECUTION_BOUNDS and value is not None:
                lo, hi = EXECUTION_BOUNDS[key]
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not lo <= value <= hi:
                    bad.append(f"phases[{i}].execution.{key} = {value!r} outside [{lo}, {hi:.4g}]")
    return bad


# =========================================================================================== policy mutation

_BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308, -1.0, 0.0, -0.0, 1e-320, 2 ** 64,
                -2 ** 63, 10 ** 400, 1e10, 3.0e9, 0.5, 7]
_BAD_VALUES = [None, True, False, "", "1.0", "nan", ".inf", "x" * 1000, [], {}, [[]], [None], [1, "a"],
               {"a": {"b": {"c": []}}}, [math.nan] * 3, [[1, 2], [3]], [1.0] * 4, [[0.0] * 3] * 2,
               [[[0.0]]], "\udcff", b"\xff\xfe".decode("latin-1"), "\x00", [1e300] * 3, -1, 0]


def _paths(node, where=()):
    """Every (path tuple) to a value in nested dicts/lists, the root excluded."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield where + (k,)
            yield from _paths(v, where + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield where + (i,)
            yield from _paths(v, where + (i,))


def _get(node, path):
    for p in path:
        node = node[p]
    return node


def _fmt_path(path):
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<root>"


def _short(v, limit=60):
    r = repr(v)
    return r if len(r) <= limit else r[:limit] + f"...({len(r)} chars)"


def mutate_policy(policy, rng, n_mutations=None):
    """1-3 random structural mutations of a deep copy of ``policy``; returns (mutated dict, description)."""
    pol = copy.deepcopy(policy)
    done = []
    for _ in range(n_mutations or int(rng.integers(1, 4))):
        paths = list(_paths(pol))
        if not paths:
            break
        # prefer the parts that matter (not the free-form diagnostics), 4 times out of 5
        core = [p for p in paths if not any(k in ("diagnostics", "source") for k in p if isinstance(k, str))]
        pool = core if core and rng.random() < 0.8 else paths
        path = pool[int(rng.integers(0, len(pool)))]
        parent, key = _get(pol, path[:-1]), path[-1]
        old = parent[key]
        op = int(rng.integers(0, 10))
        if op == 0 and isinstance(parent, dict):
            del parent[key]
            done.append(f"deleted {_fmt_path(path)}")
            continue
        if op == 0:
            parent.pop(key)
            done.append(f"removed element {_fmt_path(path)}")
            continue
        if op in (1, 2):
            new = _BAD_NUMBERS[int(rng.integers(0, len(_BAD_NUMBERS)))]
        elif op == 3:
            new = _BAD_VALUES[int(rng.integers(0, len(_BAD_VALUES)))]
        elif op == 4 and isinstance(old, (int, float)) and not isinstance(old, bool):
            new = old * float(rng.choice([-1.0, 10.0, 1e3, 1e6, 1e-6, 1.0 + 1e-3]))
        elif op == 5 and isinstance(old, list):  # wrong shape: grow, shrink, nest, transpose
            how = int(rng.integers(0, 4))
            new = (old + old[:1]) if how == 0 else old[:-1] if how == 1 else [old] if how == 2 else \
                (np.asarray(old, dtype=object).T.tolist() if old and isinstance(old[0], list) else old * 2)
        elif op == 6:  # a huge list
            # (larger ones: minutes of YAML parsing)
            new = [float(rng.normal())] * int(rng.choice([50, 500, 5_000]))
        elif op == 7:  # nested garbage
            new = old
            for _ in range(int(rng.integers(1, 60))):
                new = [new] if rng.random() < 0.5 else {"x": new}
        elif op == 8 and isinstance(old, (int, float)) and not isinstance(old, bool):
            new = str(old)  # a number as a string
        elif op == 8:
            new = {"speed": 0.01}  # a mapping where something else was
        else:
            new = _BAD_NUMBERS[int(rng.integers(0, len(_BAD_NUMBERS)))] if rng.random() < 0.5 else \
                float(rng.normal(0.0, 10.0 ** rng.uniform(-3, 12)))
        parent[key] = new
        done.append(f"{_fmt_path(path)}: {_short(old, 40)} -> {_short(new)}")
    return pol, "; ".join(done)


def text_mutation(yaml_text: str, rng):
    """A mutation of the policy file's text/bytes; returns (bytes, description)."""
    op = int(rng.integers(0, 9))
    raw = yaml_text.encode()
    if op == 0:  # YAML aliases (a small billion-laughs)
        levels = [f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join([f"*{chr(97 + i)}"] * 4) + "]\n"
                  for i in range(8)]
        bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(levels)
        return (bomb + yaml_text).encode(), "YAML anchors/aliases prepended (billion laughs, 9 levels)"
    if op == 1:  # an alias inside the policy
        t = yaml_text.replace("phases:\n", "phases: &ph\n", 1) + "again: *ph\n"
        return t.encode(), "an anchor on phases and an alias to it"
    if op == 2:  # non-UTF-8 bytes
        at = int(rng.integers(0, len(raw)))
        bad = bytes([int(rng.choice([0xff, 0xfe, 0xc3, 0x80, 0xed]))])
        return raw[:at] + bad + raw[at:], f"byte {bad!r} inserted at {at} (not UTF-8)"
    if op == 3:  # random bit flips in the text
        return corrupt_bytes(raw, "bitflip", rng)
    if op == 4:
        return corrupt_bytes(raw, "cut", rng)
    if op == 5:  # a very large file
        size = int(rng.choice([9 * 1024 * 1024, 20 * 1024 * 1024]))
        return raw + b"\n#" + b"x" * size, f"padded with a {size}-byte comment (file > 8 MiB)"
    if op == 6:  # deep nesting
        depth = int(rng.choice([200, 600]))  # 600: past the parser's recursion (deeper: O(n^2) scan)
        return raw + b"\nextra: " + b"[" * depth + b"]" * depth, f"a list nested {depth} deep appended"
    if op == 7:  # YAML tags
        tag = str(rng.choice(["!!python/object/apply:os.system ['true']", "!!binary AAAA", "!!set {a, b}",
                              "!!timestamp 2001-12-14", "!!float .nan", "!!int 0x7fffffffffffffffffff"]))
        t = yaml_text.replace("frame: world", f"frame: world\nextra: {tag}", 1)
        return t.encode(), f"a YAML tag added: extra: {tag}"
    return b"\x00" * int(rng.integers(0, 64)) if rng.random() < 0.5 else b"", "empty or NUL-only file"


# ================================================================================================ messages

def bad_floats(rng, n):
    pool = np.array([math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, 0.0, -0.0,
                     1e30, -1e30, 1.0, 1e6])
    out = rng.normal(0.0, 10.0 ** rng.uniform(-3, 3, n))
    pick = rng.random(n) < 0.5
    out[pick] = pool[rng.integers(0, len(pool), int(pick.sum()))]
    return out.tolist()


FRAMES = ["world", "", "tool0", "world ", "/world", "x" * 1000, "wörld", "world\u0000", "base_link", "World"]


def stamp_pair(rng, i):
    """(sec, nanosec) of a header stamp: zero, negative, far future, backwards, random."""
    choice = int(rng.integers(0, 7))
    if choice == 0:
        return 0, 0
    if choice == 1:
        return int(rng.integers(-2 ** 31, 0)), int(rng.integers(0, 10 ** 9))
    if choice == 2:
        return 2 ** 31 - 1, 999_999_999
    if choice == 3:
        return max(0, 10_000 - i), 0  # backwards
    if choice == 4:
        return int(rng.integers(-2 ** 31, 2 ** 31)), int(rng.integers(0, 2 ** 32))  # nanosec past 1e9 too
    if choice == 5:
        return i // 500, (i % 500) * 2_000_000
    return 1, 0


# ================================================================================================ ROS calls

def ros_call(client, srv_type, name, request, timeout=10.0):
    """Call service ``name`` through a :class:`lmc.ros_client.RosClient`; returns the response or raises
    TimeoutError / RuntimeError (service missing)."""
    import time

    key = (srv_type, name)
    cache = client.__dict__.setdefault("_fuzz_clients", {})
    cli = cache.get(key)
    if cli is None:
        cli = cache[key] = client.node.create_client(srv_type, name)
    if not cli.wait_for_service(timeout_sec=min(timeout, 5.0)):
        raise RuntimeError(f"service {name} not available")
    fut = cli.call_async(request)
    deadline = time.monotonic() + timeout
    while not fut.done():
        if time.monotonic() > deadline:
            cli.remove_pending_request(fut)
            raise TimeoutError(f"no answer from {name} within {timeout} s")
        time.sleep(0.002)
    return fut.result()


def wait_service(client, srv_type, name, timeout, check=None):
    """Wait until ``name`` is offered (``check()`` may raise, e.g. a node died)."""
    import time

    cli = client.node.create_client(srv_type, name)
    deadline = time.monotonic() + timeout
    try:
        while not cli.wait_for_service(timeout_sec=0.2):
            if check is not None:
                check()
            if time.monotonic() > deadline:
                raise TimeoutError(f"service {name} not offered after {timeout} s")
    finally:
        client.node.destroy_client(cli)
