"""The error types whose message is the whole story for a user (printed as one line, no traceback).

The one list of them: the learner node answers a ``~/learn`` that fails with one of these by its message, and
``lmc`` (``lmc.cli.known_errors``) adds only the errors of its own process orchestration.
"""
from __future__ import annotations

from lmc_learning.preprocess import DemoError, LearningError
from lmc_msgs_py.bags import BagError
from lmc_msgs_py.policy import PolicyError

USER_ERRORS = (BagError, PolicyError, DemoError, LearningError, ValueError, FileNotFoundError,
               FileExistsError)
"""Raised for bad input anywhere in the pipeline (all are ValueError subclasses or plain file errors)."""


def user_error_types():
    """:data:`USER_ERRORS`, the exception classes raised for bad input anywhere in the pipeline."""
    return USER_ERRORS
