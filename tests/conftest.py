"""Test session set-up: DDS stays on loopback, each session gets its own ROS domain, plots go to Agg."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
_INDEX = int(_WORKER.lstrip("gw") or 0) if _WORKER else 0  # the xdist worker's number
if "LMC_TEST_DOMAIN_FIXED" not in os.environ:
    # per test session, derived from the pid, so parallel runs on one machine do not cross-talk; pytest-xdist
    # workers (one session each, children of one controller) take consecutive domains from the controller's
    if _WORKER:
        n = max(1, min(100, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))
        os.environ["ROS_DOMAIN_ID"] = str(1 + ((os.getppid() % (100 // n)) * n + _INDEX) % 100)
    else:
        os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
elif _WORKER:  # a fixed domain: the workers take it and the ones after it
    os.environ["ROS_DOMAIN_ID"] = str(int(os.environ.get("ROS_DOMAIN_ID", "0")) + _INDEX)
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
