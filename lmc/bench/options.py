"""Command-line values shared by the ``lmc bench`` subcommands."""
from __future__ import annotations

import math

__all__ = ["parse_list"]

_WHAT = {int: "whole numbers", float: "numbers", str: "names"}


def parse_list(text, flag, kind=float, least=None, above=None, empty=False):
    """A comma-separated option value as a list: ``"0.3,0.005"`` -> ``[0.3, 0.005]``.

    Parameters
    ----------
    text : str
        The option's value; empty items (``"1,,2"``, a trailing comma) are skipped.
    flag : str
        The option's name, for the error (``"--mass"``).
    kind : type
        ``float``, ``int`` or ``str``.
    least, above : float, optional
        Numbers must be at least ``least`` / greater than ``above`` (and finite).
    empty : bool
        Whether no value at all (``""``) is an answer (an option that is off when not given).

    Returns
    -------
    list
        At least one value, unless ``empty``.

    Raises
    ------
    ValueError
        One line naming ``flag``, what was expected and what was given.
    """
    what = _WHAT.get(kind, kind.__name__)
    try:
        values = [kind(v.strip()) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated {what}, got {text!r}") from None
    if not values and not empty:
        raise ValueError(f"{flag}: expected at least one value, got {text!r}")
    if kind is not str:
        bound = (f" >= {least:g}" if least is not None else "") + (f" > {above:g}" if above is not None else "")
        if not all(math.isfinite(v) and (least is None or v >= least) and (above is None or v > above)
                   for v in values):
            raise ValueError(f"{flag}: expected comma-separated finite {what}{bound}, got {text!r}")
    return values
