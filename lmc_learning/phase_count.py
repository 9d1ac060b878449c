"""A phase count as a user writes it: ``"auto"`` or an integer 1..``MAX_PHASES``.

``lmc learn --phases`` and the learner node's ``phases`` parameter are both read by :func:`parse_phase_count`;
:func:`lmc_learning.multiphase.check_phases` then checks a count against the demonstrations.
"""
from __future__ import annotations

from lmc_learning.hmm import MAX_PHASES


def parse_phase_count(text, name="phases"):
    """``"auto"`` or the integer in ``text``; ValueError naming ``name`` (e.g. ``--phases``) otherwise.

    Returns
    -------
    int or "auto"
    """
    if text == "auto":
        return "auto"
    try:
        k = int(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an integer 1..{MAX_PHASES} or 'auto', got {text!r}") from None
    if not 1 <= k <= MAX_PHASES:
        raise ValueError(f"{name}: expected an integer 1..{MAX_PHASES} or 'auto', got {k}")
    return k
