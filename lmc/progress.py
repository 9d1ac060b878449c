"""Progress bars for the long jobs: the count done, the time left, on stderr.

A bar shows only where a person watches: stderr is a terminal, ``tqdm`` is installed, and the command does not
write its JSON to stdout (:func:`quiet`, set by the CLI for ``--json`` without a file). Everywhere else
:func:`bar` gives an object with the same methods that draws nothing, and the jobs' own lines (one per
finished trial, with the time left) stay as they are: a log file or a pipe keeps them in full.
"""
from __future__ import annotations

import sys

_QUIET = []


def quiet(on=True):
    """No bars from now on (``on``), or bars again where stderr is a terminal."""
    _QUIET[:] = [True] if on else []


def active():
    """True when a bar would be drawn (see the module docstring)."""
    if _QUIET or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return False
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


class _NoBar:
    """What :func:`bar` gives where no bar is drawn: the jobs' lines go to their own ``say``."""

    drawn = False

    def update(self, n=1):
        pass

    def write(self, text):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class _Bar(_NoBar):
    drawn = True

    def __init__(self, total, desc, unit):
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=True,
                         bar_format="{desc}: {n_fmt}/{total_fmt} {unit}s |{bar}| {elapsed} elapsed, "
                                    "{remaining} left")

    def update(self, n=1):
        self._bar.update(n)

    def write(self, text):
        """A line above the bar (the bar is redrawn below it)."""
        self._bar.write(text, file=sys.stderr)

    def close(self):
        self._bar.close()


def bar(total, desc, unit="trial"):
    """A progress bar over ``total`` items named ``desc`` (a context manager), or one that draws nothing."""
    return _Bar(total, desc, unit) if active() and total > 1 else _NoBar()


class Ticker:
    """A bar that learns its total from the first call: ``tick(done, total)`` after each item, for code
    below the app that reports progress through a plain callable (it cannot import this module).
    ``close()`` ends it; a context manager."""

    def __init__(self, desc, unit="item"):
        self.desc, self.unit = desc, unit
        self._bar = None

    def __call__(self, done, total):
        if self._bar is None:
            self._bar = bar(int(total), self.desc, self.unit)
            self._done = 0
        self._bar.update(int(done) - self._done)
        self._done = int(done)

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
