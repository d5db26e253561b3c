"""The live operator view (servo.view.live): the server's endpoints and its STOP token in-process,
and the whole page in a real headless browser (Debian's Chromium + chromedriver, via selenium)
against a real ``lumenseg-servo`` run: the page loads, the frame updates, the plots grow, STOP
stops the loop (exit 3, ABORT in telemetry)."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from servo.loop import signals
from servo.loop.validate import check_view
from servo.view.live import LiveView, LiveViewError
from servo.view.recorder import OperatorView

pytest.importorskip("aiohttp")


def _get(url: str, headers: dict | None = None, data: bytes | None = None):
    req = urllib.request.Request(url, data=data, headers=headers or {},
                                 method="POST" if data is not None else "GET")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


@pytest.fixture
def live():
    signals.reset()
    lv = LiveView("127.0.0.1", 0, log=lambda m: None)
    yield lv
    lv.close()
    signals.reset()


def test_state_frame_and_stop_token(live):
    base = f"http://127.0.0.1:{live.port}"
    assert _get(base + "/frame.jpg")[0] == 204          # nothing published yet
    view = OperatorView(None, 10.0, (64, 48), 10.0, 5.0, live=live)
    mask = np.zeros((48, 64), np.uint8)
    mask[10:20, 30:40] = 1
    det = type("D", (), {"mask": mask, "center": (35.0, 15.0)})()
    for k in range(3):
        view.update(np.full((48, 64, 3), 90, np.uint8), det,
                    {"t": 0.1 * k, "state": "CENTER", "rho": 12.5 - k, "qdot1": 0.01,
                     "e_mm": float("nan")})
    status, body = _get(base + "/state?since=1")
    s = json.loads(body)
    assert status == 200 and s["seq"] == 3 and [r["seq"] for r in s["rows"]] == [2, 3]
    assert s["rows"][-1]["rho"] == 10.5 and s["rows"][-1]["e_mm"] is None  # NaN -> null
    status, jpeg = _get(base + "/frame.jpg")
    assert status == 200 and jpeg[:2] == b"\xff\xd8"
    assert _get(base + "/static/../live.py")[0] == 404
    assert _get(base + "/state?since=x")[0] == 400
    # STOP: refused without the token, and the loop's stop path untouched
    assert _get(base + "/stop", data=b"")[0] == 403
    assert _get(base + "/stop", {"X-Stop-Token": "wrong"}, b"")[0] == 403
    assert signals.stop_requested() is None
    assert _get(base + "/stop", {"X-Stop-Token": live.token}, b"")[0] == 200
    assert signals.stop_requested() == "STOP (live view)"


def test_a_taken_port_is_one_clear_error(live):
    with pytest.raises(LiveViewError, match=f"cannot serve on 127.0.0.1:{live.port}"):
        LiveView("127.0.0.1", live.port, log=lambda m: None)


@pytest.mark.parametrize(("view", "msg"), [
    ({"video": "yes"}, "view.video='yes': expected true, false or auto"),
    ({"live": "on"}, "view.live='on': expected true or false"),
    ({"port": 70000}, "view.port"), ({"port": 1.5}, "view.port"),
    ({"host": ""}, "view.host=''"), ({"fps": 0}, "view.fps"),
])
def test_bad_view_settings_name_the_key(view, msg):
    with pytest.raises(ValueError, match=re.escape(msg)):
        check_view(view)


def _chromium():
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    drv = shutil.which("chromedriver")
    return exe, drv


@pytest.mark.skipif(None in _chromium(), reason="Debian's chromium and chromium-driver are not "
                    "installed (apt-get install chromium chromium-driver; .ci/run installs them)")
def test_the_page_in_a_headless_browser_stops_the_run(tmp_path):
    webdriver = pytest.importorskip("selenium.webdriver")
    exe, drv = _chromium()
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "servo.cli", "task=run", "rig=sim", "detector=oracle",
           "phantom_id=A", f"out_dir={out}", f"runs_dir={tmp_path}", "view.live=true",
           "view.port=0", "loop.max_time_s=600", "view.video=true"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    lines: list[str] = []
    url = threading.Event()
    found: dict = {}

    def read():
        for line in proc.stderr:
            lines.append(line)
            m = re.search(r"live view: (http://\S+)", line)
            if m:
                found["url"] = m.group(1)
                url.set()
    threading.Thread(target=read, daemon=True).start()
    opts = webdriver.ChromeOptions()
    opts.binary_location = exe
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              f"--user-data-dir={tmp_path / 'chrome'}", "--window-size=1200,900"):
        opts.add_argument(a)
    from selenium.webdriver.chrome.service import Service

    driver = None
    try:
        assert url.wait(120), "no live view URL on the console:\n" + "".join(lines)
        driver = webdriver.Chrome(service=Service(drv), options=opts)
        driver.get(found["url"])
        assert "lumenseg live view" in driver.title

        def ticks() -> int:
            return int(driver.find_element("id", "ticks").text or 0)
        t_end = time.monotonic() + 60
        while ticks() < 5 and time.monotonic() < t_end:
            time.sleep(0.2)
        n1, src1 = ticks(), driver.find_element("id", "frame").get_attribute("src")
        time.sleep(1.0)
        n2, src2 = ticks(), driver.find_element("id", "frame").get_attribute("src")
        assert n2 > n1 >= 5                         # the rows keep coming
        assert src1 != src2 and "/frame.jpg" in src2  # the frame updates
        t_end = time.monotonic() + 20
        while not driver.execute_script("return document.getElementById('frame').naturalWidth") \
                and time.monotonic() < t_end:
            time.sleep(0.2)
        assert driver.execute_script("return document.getElementById('frame').naturalWidth") > 0
        pts = driver.execute_script("return document.querySelectorAll('.uplot').length")
        assert pts == 3                              # rho, e_z, contact force
        if os.environ.get("LUMENSEG_SCREENSHOT"):  # the docs' picture, once the robot steers
            t_end = time.monotonic() + 60
            while (driver.find_element("id", "state").text in ("CALIBRATE", "-")
                   or ticks() < 80) and time.monotonic() < t_end:
                time.sleep(0.2)
            driver.save_screenshot(os.environ["LUMENSEG_SCREENSHOT"])
        driver.find_element("id", "stop").click()
        rc = proc.wait(60)
    finally:
        if driver is not None:
            driver.quit()
        if proc.poll() is None:
            proc.kill()
    assert rc == 3, "".join(lines)
    with open(out / "telemetry.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[-1]["state"] == "ABORT" and "STOP (live view)" in rows[-1]["event"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "ABORT" and summary["video"] == "run.mp4"
    import cv2

    cap = cv2.VideoCapture(str(out / "run.mp4"))
    # every control tick is one MP4 frame (the stop row is written after the last tick)
    assert len(rows) - 1 <= int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) <= len(rows)
