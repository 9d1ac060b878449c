"""Test session set-up: DDS stays on loopback, each session gets its own ROS domain, plots go to Agg."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if "LMC_TEST_DOMAIN_FIXED" not in os.environ:
    # per test session, derived from the pid, so parallel runs on one machine do not cross-talk
    os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
