"""`lmc --version`, and `--json [FILE]` meaning the same in every subcommand that has it: one JSON document on
stdout (nothing else there), or into FILE (an existing one only with --force)."""
import argparse
import json
import re
from pathlib import Path

from lmc.cli import build_parser, main
from lmc_msgs_py.bag_cli import main as bag_info_main
from lmc_msgs_py.json_output import split_json_argv

ROOT = Path(__file__).resolve().parents[1]
BAG = str(ROOT / "bags" / "valley_0")


def _parsers(parser, path=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield path + (name,), sub
                yield from _parsers(sub, path + (name,))


def test_version(capsys):
    version = re.search(r'^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert capsys.readouterr().out.strip() == f"lmc {version}"


def test_every_json_option_is_the_same():
    found = []
    for path, p in _parsers(build_parser()):
        for action in p._actions:
            if "--json" in action.option_strings:
                found.append(path)
                assert action.nargs == "?" and action.const == "-" and action.default is None, path
                assert any("--force" in a.option_strings for a in p._actions), path
    assert ("segment",) in found and ("bench", "convergence") in found and ("bench", "search") in found


def test_bare_json_does_not_take_a_bag():
    assert split_json_argv(["--json", "b1", "b2"]) == ["--json=-", "b1", "b2"]
    assert split_json_argv(["b1", "--json", "out.json"]) == ["b1", "--json", "out.json"]
    assert split_json_argv(["b1", "--json"]) == ["b1", "--json"]


def test_bag_info_json_on_stdout_or_into_a_file(capsys, tmp_path):
    assert bag_info_main(["--json", BAG, BAG]) == 0
    cap = capsys.readouterr()
    docs = json.loads(cap.out)  # one document: the whole of stdout
    assert [d["path"] for d in docs] == [BAG, BAG] and docs[0]["message_count"] > 0
    out = tmp_path / "info.json"
    assert bag_info_main([BAG, "--json", str(out)]) == 0
    cap = capsys.readouterr()
    assert json.loads(out.read_text()) == docs[:1] and f"wrote {out}" in cap.out
    assert bag_info_main([BAG, "--json", str(out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert bag_info_main([BAG, "--json", str(out), "--force"]) == 0


def test_segment_json_on_stdout_or_into_a_file(capsys, tmp_path):
    assert main(["segment", "--json", BAG, "--phases", "1"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["n_phases"] == 1
    out = tmp_path / "seg.json"
    assert main(["segment", BAG, "--phases", "1", "--json", str(out)]) == 0
    cap = capsys.readouterr()
    assert json.loads(out.read_text()) == doc and "t_start" in cap.out  # the table stays on stdout
    assert main(["segment", BAG, "--phases", "1", "--json", str(out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
