"""Node parameters declared from one table: description, range and read-only flag in a ParameterDescriptor.

Every node lists its parameters as :class:`Param` rows and calls :func:`declare_from_table`; ``ros2 param
describe`` (or the ``describe_parameters`` service) then shows the description and, for an integer or float
parameter, its range. rclpy refuses a value outside the range, or any set of a read-only parameter, at
set time (``SetParametersResult(successful=False, reason=...)``), and a start-up override out of range
makes the node exit with one line (``run_node``: exit 2). Read-only marks the parameters a node reads once
at start: setting them later would change nothing, so it is refused rather than silently ignored.

The table and its checks are plain Python; rcl_interfaces is imported only when a descriptor is built.
"""
from __future__ import annotations

import math
from typing import NamedTuple


class Param(NamedTuple):
    """One parameter of a node.

    Attributes
    ----------
    name : str
    default : bool, int, float, str or list of one of them
        Also fixes the type (rclpy static typing) unless ``dynamic_typing``.
    description : str
        What it is, with its unit.
    range : (lo, hi) or None
        Inclusive bounds of an int or float scalar (required for them, see :func:`check_table`); None for
        other types. Arrays carry their bounds in the description (rclpy applies ranges to scalars only).
    read_only : bool
        Read once at start: only a launch file or ``--ros-args -p`` can set it.
    dynamic_typing : bool
        Accept any type (the node checks the value itself), e.g. an int for a float rate.
    expected : str or None
        What a start-up value out of range is told it should be (``NAME: expected ..., got VALUE``);
        default ``a number from lo to hi``.
    """

    name: str
    default: object
    description: str
    range: tuple | None = None
    read_only: bool = False
    dynamic_typing: bool = False
    expected: str | None = None


def is_numeric_scalar(value) -> bool:
    """True for an int or float that is not a bool (the values a range applies to)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def from_rows(rows, ranges=None, read_only=(), dynamic_typing=()):
    """A table from ``(name, default, description)`` rows (the older form of a node's list) and, by name,
    ``ranges`` ``{name: (lo, hi)}``, the names that are ``read_only`` and those with ``dynamic_typing``.

    Raises
    ------
    ValueError
        A name in ``ranges``, ``read_only`` or ``dynamic_typing`` that is no row's.
    """
    ranges = dict(ranges or {})
    names = {r[0] for r in rows}
    unknown = sorted((set(ranges) | set(read_only) | set(dynamic_typing)) - names)
    if unknown:
        raise ValueError(f"parameter {unknown[0]!r} is not in the table")
    return [Param(name, default, text, ranges.get(name), name in read_only, name in dynamic_typing)
            for name, default, text in rows]


def check_table(table, require_ranges=True) -> None:
    """Check a parameter table: unique names, a range on every numeric scalar (if ``require_ranges``), each
    default inside its range.

    Raises
    ------
    ValueError
        Naming the first row that breaks a rule (a programming error, caught by the tests).
    """
    seen = set()
    for p in table:
        if p.name in seen:
            raise ValueError(f"parameter {p.name!r} listed twice")
        seen.add(p.name)
        if not p.description:
            raise ValueError(f"parameter {p.name!r} has no description")
        if is_numeric_scalar(p.default) and (p.range is not None or require_ranges):
            if p.range is None:
                raise ValueError(f"parameter {p.name!r} is numeric but has no range")
            lo, hi = p.range
            if not (lo <= p.default <= hi) or (isinstance(p.default, float) and not math.isfinite(p.default)):
                raise ValueError(f"parameter {p.name!r}: default {p.default!r} outside its range "
                                 f"[{lo}, {hi}]")
        elif p.range is not None:
            raise ValueError(f"parameter {p.name!r}: a range applies to an int or float scalar only")


def range_text(p: Param) -> str:
    """``' [lo, hi]'`` for a ranged parameter, else ''."""
    return f" [{p.range[0]:g}, {p.range[1]:g}]" if p.range is not None else ""


def help_rows(table):
    """``(name, default, description)`` rows for :func:`lmc_msgs_py.ros_main.print_help`."""
    return [(p.name, p.default, p.description + range_text(p) + (" (read-only)" if p.read_only else ""))
            for p in table]


def descriptor(p: Param):
    """The rcl_interfaces/ParameterDescriptor of a row (range as FloatingPointRange or IntegerRange)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=p.description, read_only=p.read_only, dynamic_typing=p.dynamic_typing)
    if p.range is not None:
        lo, hi = p.range
        if isinstance(p.default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        d.additional_constraints = f"from {lo:g} to {hi:g}"
    return d


def declare_from_table(node, table) -> dict:
    """Declare every parameter of ``table`` on the rclpy ``node``; returns ``{name: value}`` as started.

    Raises
    ------
    ValueError
        A start-up value (``--ros-args -p``, a launch file) outside the range: ``NAME: expected ..., got
        VALUE`` (``run_node`` prints it and exits 2).
    rclpy.exceptions.ParameterException
        A value of the wrong type (rclpy's message names the parameter).
    """
    from rclpy.exceptions import InvalidParameterValueException

    check_table(table, require_ranges=False)  # a missing range is the tests' to catch, not a reason to stop
    values = {}
    for p in table:
        try:
            values[p.name] = node.declare_parameter(p.name, p.default, descriptor(p)).value
        except InvalidParameterValueException:
            given = getattr(node, "_parameter_overrides", {}).get(p.name)
            shown = repr(given.value) if given is not None else "a value out of range"
            raise ValueError(f"{p.name}: expected {out_of_range_text(p)}, got {shown}") from None
    return values


def out_of_range_text(p: Param) -> str:
    """What a value of ``p`` must be, for the one-line refusal."""
    if p.expected:
        return p.expected
    return f"a number from {p.range[0]:g} to {p.range[1]:g}" if p.range is not None else "a valid value"
