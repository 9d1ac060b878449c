"""Headless Chromium for the page tests: Debian's chromium and chromedriver, given by path (no download)."""
import json
import os
import shutil
import socket

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FRAME_CAP_JS = """
window.requestAnimationFrame = (cb) => window.setTimeout(() => cb(performance.now()), 100);
window.cancelAnimationFrame = (id) => window.clearTimeout(id);
"""


def browser():
    # the driver and the browser are given by path: Selenium Manager (which would look for downloads and
    # send usage stats) is not run; these say so twice
    os.environ.setdefault("SE_OFFLINE", "true")
    os.environ.setdefault("SE_AVOID_STATS", "true")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    o = Options()
    o.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader",
              "--use-angle=swiftshader", "--window-size=900,650", "--no-first-run",
              "--disable-background-networking", "--disable-component-update"):
        o.add_argument(a)
    o.set_capability("goog:loggingPrefs", {"performance": "ALL"})
    from selenium import webdriver

    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)
    # WebGL in software draws a frame in tens of ms on a loaded machine, and a page drawing 60 frames a second
    # then answers its websocket late (a status change showed after > 90 s): 10 frames a second leave the
    # page's thread free for the messages, clicks and drags
    d.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": FRAME_CAP_JS})
    return d


def page_text(d):
    """The page's text; "" while the page is too busy to answer a script (its first seconds on a loaded
    machine)."""
    from selenium.common.exceptions import TimeoutException

    try:
        return d.execute_script("return document.body.innerText")
    except TimeoutException:
        return ""


def requests(d):
    urls = set()
    for e in d.get_log("performance"):
        m = json.loads(e["message"])["message"]
        if m["method"] == "Network.requestWillBeSent":
            urls.add(m["params"]["request"]["url"])
    return urls
