"""`lmc watch` in a real browser (headless Chromium): the read-only page follows what is published over
loopback DDS — the tool's pose, the contact force, the executor's status — and draws the current phase of the
policy file it is given, read again when the file changes. Every request the page makes stays on 127.0.0.1.

The states come from :class:`lmc.watch.StatePublisher` (what ``lmc bench --watch`` publishes from its
in-process trials), driven by a real PyBullet valley run of a policy, so the page sees a real trial.
"""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _helpers import wait_until

pytest.importorskip("viser", reason="lmc watch needs viser (pip install '.[teach]')")
pytest.importorskip("selenium.webdriver", reason="the browser test needs selenium (pip install '.[teach]')")
from _browser import CHROMEDRIVER, CHROMIUM, browser, free_port, page_text, requests  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                                 reason="no chromium + chromedriver on PATH (Debian: apt-get install "
                                        "chromium chromium-driver; .ci/run installs them)")]

BAGS = Path(__file__).resolve().parents[1] / "bags"


@pytest.mark.timeout(600)
def test_watch_page_follows_a_trial_and_draws_the_policy(tmp_path):
    from lmc.bench.trials import run_trial, use_watch
    from lmc.watch import StatePublisher
    from lmc_learning.pipeline import learn_from_bags
    from lmc_sim_bridge.worlds import get_world

    res = learn_from_bags([BAGS / "valley_0", BAGS / "valley_1"], tmp_path / "learned.yaml", when_unsure="bic")
    shown = tmp_path / "shown.yaml"  # the page's file: missing at first, written by the publisher
    port = free_port()
    log = open(tmp_path / "watch.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "lmc", "watch", "--world", "valley", "--policy", str(shown),
                             "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    d = None
    publisher = StatePublisher(rate=10.0, policy_path=shown)
    try:
        wait_until(lambda: "open http://127.0.0.1:" in (tmp_path / "watch.log").read_text()
                   or proc.poll() is not None, 240, "lmc watch to serve its page", interval=0.2)
        assert proc.poll() is None, (tmp_path / "watch.log").read_text()
        d = browser()
        d.get(f"http://127.0.0.1:{port}/")
        wait_until(lambda: "waiting for tcp_pose" in page_text(d), 120,
                   lambda: f"the page; it shows {page_text(d)!r}")
        start = np.asarray(get_world("valley").start.center) + [0.01, 0.0, 0.0]
        texts = []

        def seen():
            texts.append(page_text(d))
            return "executor running" in texts[-1] and "1 translational" in texts[-1]
        with use_watch(publisher):
            # a trial long enough for the page to show it running: the sim runs faster than real time
            for _ in range(20):
                r = run_trial("valley", res.policy, start)
                if seen():
                    break
        assert r.success
        wait_until(lambda: "executor done" in page_text(d) or "executor running" in page_text(d), 60,
                   lambda: f"the executor's state on the page; it shows {page_text(d)!r}")
        text = next(t for t in texts[::-1] if "executor running" in t)
        assert "policy phase 'lmc'" in text and "1 translational and 0 rotational compliant axes" in text, text
        assert "tool at (" in text
        off = [u for u in requests(d) if not u.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:"))]
        assert not off, off
    finally:
        publisher.close()
        if d is not None:
            d.quit()
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
    assert "Traceback" not in (tmp_path / "watch.log").read_text()
