"""`lmc teach` driven by a person's actions in a real browser (headless Chromium through chromedriver).

The test starts ``lmc teach`` (sim in real time, the handle teacher, the recorder, the page), opens the page,
and for two starts (above each plate of the valley) picks the start in the list, resets the world, starts a
recording, drags the handle gizmo straight down with the mouse (the hand's spring pulls the tool onto the
plate, which turns the push into a slide into the V), holds, and stops the recording; then it switches the
page to teleoperation and teaches a third demonstration by dragging the master gizmo beside the robot the
same way (the handle follows the master's motion since the clutch). The bags are then
judged with ``lmc bag-info`` (contact fraction) and their poses (sideways travel), and ``lmc learn`` must find
one compliant axis across the valley from them. Every request the page makes must stay on 127.0.0.1 (or be
inline: ``data:`` / ``blob:``).

The page's camera is fixed (:func:`lmc.teach.camera_pose`), so the gizmo's place on screen follows from the
projection of its world position; the drag is in screen pixels.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _helpers import wait_until

pytest.importorskip("viser", reason="lmc teach needs viser (pip install '.[teach]')")
webdriver = pytest.importorskip("selenium.webdriver", reason="the browser test needs selenium "
                                                             "(pip install '.[teach]')")
from _browser import CHROMEDRIVER, CHROMIUM  # noqa: E402
from _browser import browser as _browser  # noqa: E402
from _browser import free_port as _free_port  # noqa: E402
from _browser import page_text as _page_text  # noqa: E402
from _browser import requests as _requests  # noqa: E402
pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                                 reason="no chromium + chromedriver on PATH (Debian: apt-get install "
                                        "chromium chromium-driver; .ci/run installs them)")]

from lmc.teach import CAMERA_FOV, MASTER_OFFSET, camera_pose, start_poses  # noqa: E402
from lmc_msgs_py.bags import read_demo  # noqa: E402
from lmc_sim_bridge.worlds import get_world  # noqa: E402

SCREENSHOT = os.environ.get("LMC_TEACH_SCREENSHOT")  # where to keep the page's screenshot (docs/)
KEEP = os.environ.get("LMC_TEACH_KEEP")  # a folder to copy the taught bags into, to look at them
GIZMO_SCALE = 0.12  # lmc.teach: the handle gizmo's size, m
DROP = 0.12  # m the handle is dragged down (well below the plate: the spring's force limit presses)


def project(p, cam, look, fov, w, h):
    """Pixel (x, y) of world point ``p`` for a camera at ``cam`` looking at ``look`` (+z up, vertical fov)."""
    f = np.asarray(look, float) - cam
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(p, float) - cam
    foc = (h / 2) / np.tan(fov / 2)
    return w / 2 + foc * (d @ r) / (d @ f), h / 2 - foc * (d @ u) / (d @ f)


def _lmc(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "lmc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def teach(tmp_path):
    port = _free_port()
    out = tmp_path / "bags"
    log = open(tmp_path / "teach.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "lmc", "teach", "--world", "valley", "--out", str(out),
                             "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_until(lambda: "open http://127.0.0.1:" in (tmp_path / "teach.log").read_text()
                   or proc.poll() is not None, 240, "lmc teach to serve its page", interval=0.2)
        assert proc.poll() is None, (tmp_path / "teach.log").read_text()
        yield f"http://127.0.0.1:{port}/", out, tmp_path / "teach.log"
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _button(d, text):
    from selenium.webdriver.common.by import By

    return d.find_element(By.XPATH, f"//button[.//text()[normalize-space()='{text}']]")


def _choose(d, field, option):
    """Pick ``option`` in the list box labelled ``field`` (a Mantine Select: a combobox and its options)."""
    from selenium.webdriver.common.by import By

    box = f"//label[normalize-space()='{field}']/following::input[@role='combobox'][1]"
    d.find_element(By.XPATH, box).click()
    wait_until(lambda: d.find_elements(By.XPATH, f"//*[@role='option'][normalize-space()='{option}']"), 10,
               f"the option {option!r}")
    d.find_element(By.XPATH, f"//*[@role='option'][normalize-space()='{option}']").click()


def _slid_in_contact(text, start_x, sideways=0.012, contact=40):
    """The page says contact, with the tool moved more than ``sideways`` m across the valley (x) from its
    start, and the recording so far in contact at least ``contact`` % of its time (the page's estimate)."""
    m = re.search(r"contact: .*\n.*tool at \((-?[0-9.]+),", text)
    c = re.search(r"recording \S+: [0-9.]+ s, contact ([0-9]+) %", text)
    return (m is not None and abs(float(m.group(1)) - start_x) > sideways and c is not None
            and int(c.group(1)) >= contact)


def _drag_handle(d, handle_world, drop, seconds=1.5, steps=15):
    """Press on the gizmo's z arrow (above the handle) and move the mouse down by ``drop`` m of world z."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    canvas = d.find_element(By.TAG_NAME, "canvas")
    w, h = d.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.width, r.height]",
                            canvas)
    cam, look = camera_pose(get_world("valley"))
    grab = np.asarray(handle_world, float) + [0.0, 0.0, 0.6 * GIZMO_SCALE]
    x0, y0 = project(grab, cam, look, CAMERA_FOV, w, h)
    _, y1 = project(grab - [0.0, 0.0, drop], cam, look, CAMERA_FOV, w, h)
    chain = ActionChains(d, duration=int(1000 * seconds / steps))
    chain.move_to_element_with_offset(canvas, int(x0 - w / 2), int(y0 - h / 2)).click_and_hold()
    for k in range(1, steps + 1):
        chain.move_to_element_with_offset(canvas, int(x0 - w / 2), int(y0 + (y1 - y0) * k / steps - h / 2))
    chain.pause(0.5).release().perform()  # the hand keeps the last target until "Let go"


@pytest.mark.timeout(900)  # a page rendering WebGL in software on a loaded machine starts in a minute or more
def test_teach_kinesthetic_and_teleoperated_demonstrations_in_a_browser_learn_the_valley(teach, tmp_path):
    from selenium.webdriver.common.by import By

    url, out, log = teach
    d = _browser()
    try:
        d.get(url)
        wait_until(lambda: "Start recording" in _page_text(d) and "tool at (" in _page_text(d), 90,
                   lambda: f"the page to show the robot; it shows {_page_text(d)!r}")
        poses = start_poses("valley")
        spec = get_world("valley")
        bags = []
        # two kinesthetic demonstrations (the gizmo is the handle), then one teleoperated: the gizmo is a
        # master device beside the robot whose motion since the clutch moves the handle (relative mapping),
        # so the same downward drag of the master teaches the same slide
        for i, mode in ((0, "kinesthetic"), (1, "kinesthetic"), (1, "teleoperation")):
            if mode == "teleoperation":
                _choose(d, "Mode", "teleoperation")
                wait_until(lambda: "mode teleoperation" in log.read_text(), 90, "the switch to teleoperation")
            label = f"demonstration {i} start"
            resets = log.read_text().count(f"reset to {label}")
            _choose(d, "Start pose", label)
            _button(d, "Reset world").click()
            p, _ = poses[label]
            wait_until(lambda: log.read_text().count(f"reset to {label}") > resets, 90, f"the reset to {label}")
            wait_until(lambda: f"tool at ({p[0]:.3f}" in _page_text(d), 90,
                       lambda: f"the page to show the new start; it shows {_page_text(d)!r}")
            _button(d, "Start recording").click()
            rec = wait_until(lambda: re.search(r"\nrecording (\S+):", _page_text(d)), 90,
                             lambda: f"the recording to start; page {_page_text(d)!r}, "
                                     f"log {log.read_text()[-800:]!r}")
            bags.append(out / rec.group(1))
            handle = p + [0.0, 0.0, spec.tool.tcp_offset]  # tool pointing down: the handle is above the TCP
            _drag_handle(d, handle + (MASTER_OFFSET if mode == "teleoperation" else 0.0), DROP)
            wait_until(lambda: _slid_in_contact(_page_text(d), p[0]), 90,
                       lambda: f"the tool to slide in contact ({mode}); page {_page_text(d)!r}")
            _button(d, "Stop recording").click()
            wait_until(lambda: bags[-1].name in _page_text(d).split("last bag:")[-1], 90, "the bag's summary")
            _button(d, "Let go").click()
        if SCREENSHOT:
            d.save_screenshot(SCREENSHOT)
        urls = _requests(d)
    finally:
        d.quit()
    local = ("http://127.0.0.1:", "ws://127.0.0.1:", "data:", "blob:")
    outside = sorted(u for u in urls if not u.startswith(local))
    assert not outside, f"the page fetched from outside loopback: {outside[:5]}"

    assert sorted(p.name for p in out.iterdir() if p.name != ".logs") == sorted(b.name for b in bags)
    if KEEP:
        for b in bags:
            shutil.copytree(b, Path(KEEP) / b.name, dirs_exist_ok=True)
    res = _lmc("bag-info", "--json", "-", *bags)
    assert res.returncode == 0, res.stderr
    across = np.asarray(spec.geometry["across_dir"], float)
    for bag, info in zip(bags, json.loads(res.stdout)):
        assert info["contact_fraction"] > 0.2, (bag, info)
        demo = read_demo(bag)
        sideways = float(np.ptp(demo.position_world @ across))
        assert sideways > 0.010, (bag, sideways)  # the plate turned the downward drag into a slide

    policy = tmp_path / "policy.yaml"
    res = _lmc("learn", *bags, "-o", policy, "--json", "-")
    assert res.returncode == 0, res.stderr
    from lmc_msgs_py.policy import load_policy

    tr = load_policy(policy)["phases"][0]["translation"]
    assert len(tr["compliant_axes"]) == 1, tr
    assert abs(np.dot(tr["compliant_axes"][0], across)) > np.cos(np.deg2rad(10.0)), tr["compliant_axes"]
