"""``lmc.bench.options.parse_list``: the comma-separated values of the ``lmc bench`` options."""
import pytest

from lmc.bench.options import parse_list


def test_values_of_each_kind():
    assert parse_list("0.3, 0.005,", "--friction") == [0.3, 0.005]
    assert parse_list("100,200", "--sweep-samples", int) == [100, 200]
    assert parse_list("A,B,,E", "--configs", str) == ["A", "B", "E"]
    assert parse_list("", "--budgets", empty=True) == []


@pytest.mark.parametrize("text, kwargs, expected", [
    ("0.3,x", {}, "expected comma-separated numbers"),
    ("1.5", {"kind": int}, "expected comma-separated whole numbers"),
    ("", {}, "expected at least one value"),
    (" , ", {}, "expected at least one value"),
    ("0.5,-1", {"above": 0.0}, "finite numbers > 0"),
    ("-0.1", {"least": 0.0}, "finite numbers >= 0"),
    ("1,nan", {}, "finite numbers"),
    ("1,inf", {"least": 0.0}, "finite numbers >= 0"),
])
def test_bad_values_are_refused_in_one_line_naming_the_option(text, kwargs, expected):
    with pytest.raises(ValueError) as exc:
        parse_list(text, "--mass", **kwargs)
    msg = str(exc.value)
    assert msg.startswith("--mass: ") and expected in msg and repr(text) in msg and "\n" not in msg
