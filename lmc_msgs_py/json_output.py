"""``--json [FILE]``, the same in every ``lmc`` subcommand that has it.

- ``--json``: exactly one JSON document on stdout, and nothing else there (the table, progress and
  "wrote ..." lines go to stderr), so ``lmc ... --json | jq`` works.
- ``--json FILE``: the same document written to FILE (an existing file only with ``--force``); the usual
  output stays on stdout.

A command that also takes positional arguments (bags) reads the word after ``--json`` as FILE only if it
ends in ``.json``; else ``--json`` means stdout and the word stays a positional argument
(:func:`split_json_argv`). ``--json=FILE`` always names a file.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

STDOUT = "-"


def add_json_option(parser, what="the results"):
    """Add ``--json [FILE]`` to an argparse parser (``dest="json"``: None, :data:`STDOUT` or a path)."""
    parser.add_argument("--json", nargs="?", const=STDOUT, default=None, metavar="FILE",
                        help=f"{what} as one JSON document: on stdout (everything else then goes to "
                             f"stderr), or into FILE (an existing one only with --force)")


def split_json_argv(argv):
    """``argv`` with a bare ``--json`` kept from taking the next word unless that word ends in ``.json``
    (for commands with positional arguments)."""
    out, argv = [], list(argv)
    for i, tok in enumerate(argv):
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if tok == "--json" and nxt is not None and not nxt.startswith("-") and not nxt.endswith(".json"):
            out.append(f"--json={STDOUT}")
        else:
            out.append(tok)
    return out


def human_stream(json_dest):
    """Where the human-readable output goes: stderr when the JSON document takes stdout."""
    return sys.stderr if json_dest == STDOUT else sys.stdout


def emit_json(doc, json_dest, indent=None):
    """Write ``doc`` to stdout (``json_dest == "-"``) or to the file ``json_dest``; returns the file's path,
    or None for stdout."""
    text = json.dumps(doc, indent=indent)
    if json_dest == STDOUT:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
        return None
    path = Path(json_dest)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")
    return path
