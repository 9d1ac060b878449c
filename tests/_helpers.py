"""Small helpers shared by the tests."""
import time


def wait_until(cond, timeout, what, interval=0.01):
    """Poll ``cond()`` until it returns something truthy and return that; after ``timeout`` s raise an
    AssertionError naming ``what`` (a string, or a callable giving one, e.g. with the state at the time)."""
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for "
                                 f"{what() if callable(what) else what}")
        time.sleep(interval)
