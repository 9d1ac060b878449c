"""The error types whose message is the whole story for a user (printed as one line, no traceback)."""


def user_error_types():
    """Exception classes raised for bad input anywhere in the pipeline (all are ValueError subclasses or
    plain file errors)."""
    from lmc_learning.preprocess import DemoError, LearningError
    from lmc_msgs_py.bags import BagError
    from lmc_msgs_py.policy import PolicyError

    return (BagError, PolicyError, DemoError, LearningError, ValueError, FileNotFoundError, FileExistsError)
