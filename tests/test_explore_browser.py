"""`stickslip explore` in a real browser: the server in a subprocess, the page driven by
Debian's headless chromium through selenium (chromedriver at /usr/bin/chromedriver, so
nothing is downloaded). Skipped, saying why, where chromium, chromedriver, selenium or the
app extra is missing. ``STICKSLIP_SCREENSHOT=PATH`` also saves the page's screenshot there
(how docs/img/explore.png is made); it always goes to the test's tmp dir."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

import numpy as np
import pytest

from stickslip.app import compute as C
from stickslip.control.controllers import get_strategy
from stickslip.sweeps.maps import run_map
from stickslip.core.simulation import SimSettings, simulate

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = "/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver") else shutil.which("chromedriver")
try:
    import dash  # noqa: F401
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException
    from selenium.webdriver.support.ui import WebDriverWait
    MISSING = None
except ImportError as e:
    MISSING = f"{e.name} is not installed (pip install -e '.[test]')"
if MISSING is None and not CHROMIUM:
    MISSING = "Debian's chromium is not installed (apt-get install chromium)"
if MISSING is None and not DRIVER:
    MISSING = "chromedriver is not installed (apt-get install chromium-driver)"

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(MISSING is not None, reason=f"no browser test: {MISSING}")]

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1400,1900"]
WAIT = 120  # s: a generous bound on waits for the page (first compilation included)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _status(url):
    with urllib.request.urlopen(url + "_stickslip/status", timeout=5) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def server():
    port = _free_port()
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "explore", "--no-browser",
                             "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}/"
    deadline = time.monotonic() + WAIT
    try:
        while True:
            try:
                if _status(url)["warm"]:
                    break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                log.seek(0)
                raise AssertionError("the server did not start: " + log.read().decode()[-2000:])
            time.sleep(0.3)
        yield url
    finally:
        proc.terminate()
        proc.wait(30)
        log.seek(0)
        out = log.read().decode()
        assert "Traceback" not in out, out[-3000:]


@pytest.fixture
def page(server):
    profile = tempfile.mkdtemp(prefix="stickslip_chromium_")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for f in FLAGS + [f"--user-data-dir={profile}"]:
        opts.add_argument(f)
    drv = webdriver.Chrome(service=Service(DRIVER), options=opts)
    try:
        drv.get(server)
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _wait(drv, cond, what):
    # Dash re-renders components: an element found a moment ago may be replaced (stale)
    # before it is read; and its dcc components (Dropdown, Slider, Graph, Upload) are loaded
    # lazily, so one may not be in the page yet when a plain html element already is (seen
    # in CI under load). The condition is then simply evaluated again.
    return WebDriverWait(drv, WAIT, poll_frequency=0.2,
                         ignored_exceptions=(StaleElementReferenceException,
                                             NoSuchElementException)).until(
        lambda d: cond(d), message=f"timed out waiting for {what}")


def _find(drv, css):
    """The element matching ``css`` once it is in the page and shown."""
    return _wait(drv, lambda d: next((e for e in d.find_elements(By.CSS_SELECTOR, css)
                                      if e.is_displayed()), False), css)


def _displayed(drv, id_):
    """Whether the element ``id_`` is shown now (found afresh, so never stale)."""
    return drv.find_element(By.ID, id_).is_displayed()


def _text(drv, id_):
    return drv.find_element(By.ID, id_).get_attribute("textContent")


def _settled_plot_area(drv, graph):
    """The plot area of the Plotly graph ``graph`` once its size and place stopped
    changing: a graph laid out again after it appeared (its colour bar, its title) moves
    its plot area, and a click at a centre measured before that lands on another cell
    (seen in CI: the top row's instead of the middle's)."""
    last = [None]

    def settled(d):
        areas = d.find_elements(By.CSS_SELECTOR, f"{graph} .nsewdrag")
        if not areas:
            return False
        r = areas[0].rect
        rect = tuple(round(r[k]) for k in ("x", "y", "width", "height"))
        same, last[0] = rect == last[0] and rect[2] > 0, rect
        return areas[0] if same else False
    return WebDriverWait(drv, WAIT, poll_frequency=0.5,
                         ignored_exceptions=(StaleElementReferenceException,)).until(
        settled, message=f"timed out waiting for {graph}'s plot area to settle")


def _sss_shown(drv):
    return _text(drv, "sss-value")


def _upload_input(drv, id_="map-upload"):
    return _wait(drv, lambda d: d.find_elements(By.CSS_SELECTOR, f"#{id_} input[type=file]"),
                 f"the {id_} input")[0]


def _type(drv, id_, text):
    """Replace a text field's value (select all, type, Enter: debounced fields update)."""
    box = _find(drv, f"#{id_}")
    box.click()
    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(text, Keys.ENTER)


def _choose(drv, dropdown_id, label_part):
    """Pick an option of a dcc.Dropdown by (part of) its label."""
    _find(drv, f"#{dropdown_id}").click()
    opt = _wait(drv, lambda d: [o for o in d.find_elements(By.XPATH, "//*[@role='option']")
                                if label_part in o.text], f"option {label_part}")
    opt[0].click()


@pytest.mark.slow
def test_slider_moves_the_response_to_the_apis_value(page, tmp_path):
    first = _wait(page, lambda d: _sss_shown(d) or False, "the first response")
    assert float(first) == simulate(100.0, 245.0).sss  # the page's initial point
    handle = _find(page, "#rpm [role='slider']")
    handle.click()
    for _ in range(20):
        handle.send_keys(Keys.ARROW_RIGHT)
    _wait(page, lambda d: handle.get_attribute("aria-valuenow") == "120", "the slider at 120")
    expected = simulate(120.0, 245.0).sss
    _wait(page, lambda d: _sss_shown(d) == repr(float(expected)), f"SSS {expected!r} at 120 RPM")
    assert _text(page, "sss") == f"{expected:.4f}"
    assert "--rpm 120 --wob 245" in _text(page, "command")
    # the downloads arrive as files: the settings TOML and the figure drawn by the browser
    page.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow",
                                                      "downloadPath": str(tmp_path)})
    page.find_element(By.ID, "dl-toml").click()
    page.find_element(By.ID, "dl-png").click()
    toml, png = tmp_path / "stickslip_settings.toml", tmp_path / "stickslip_response.png"
    _wait(page, lambda d: toml.exists() and png.exists() and png.stat().st_size > 0, "downloads")
    assert "--rpm 120 --wob 245" in toml.read_text()
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_invalid_gain_shows_its_message_beside_the_field(page):
    _wait(page, lambda d: _sss_shown(d) or False, "the first response")
    _choose(page, "strategy", "s1:")
    _find(page, "#kP")  # shown once s1 is chosen
    expected = simulate(100.0, 245.0, control=get_strategy("s1").law({"kP": 1e4, "kD": 100.0})).sss
    _wait(page, lambda d: _sss_shown(d) == repr(float(expected)), "the s1 response")
    _type(page, "kP", "abc")
    msg = "kP must be a number [N·m/rad], got 'abc'"
    _wait(page, lambda d: _text(d, "msg-kP") == msg, "the kP message")
    assert _text(page, "sss") == "–" and "Traceback" not in page.page_source
    _type(page, "kP", "2e5")  # out of bounds: the bounds come from GAIN_BOUNDS
    _wait(page, lambda d: _text(d, "msg-kP").startswith("kP must be in [0, 100000] N·m/rad"),
          "the bounds message")
    _type(page, "kP", "1e4")  # and back: the page lives
    _wait(page, lambda d: _text(d, "msg-kP") == "" and _sss_shown(d) == repr(float(expected)),
          "the message cleared")


@pytest.mark.slow
def test_load_a_map_and_click_a_cell(page, tmp_path):
    settings = SimSettings(duration=100.0)
    result = run_map("imposed", np.linspace(40, 160, 5), np.linspace(100, 300, 5), settings=settings,
                     out=tmp_path / "map.nc", progress=False)
    _upload_input(page).send_keys(
        str(tmp_path / "map.nc"))
    _wait(page, lambda d: _text(d, "map-progress").startswith("loaded map.nc: 5 wob x 5 rpm"),
          "the map loaded")
    drag = _settled_plot_area(page, "#map")
    drag.click()  # the middle of the plot area: the middle cell (100 RPM, 200 kN)
    _wait(page, lambda d: d.find_elements(By.ID, "cell-sss-value"), "the cell's run")
    expected = simulate(100.0, 200.0, settings=settings).sss
    assert _text(page, "cell-sss-value") == repr(float(expected)) == repr(float(result.sss[2, 2]))
    assert "cell 100 RPM, 200 kN" in _text(page, "cell-numbers")
    # the page with a response, a map and a cell: the test's artifact (and the README's)
    shot = tmp_path / "explore.png"
    page.save_screenshot(str(shot))
    assert shot.read_bytes()[:4] == b"\x89PNG"
    print(f"screenshot: {shot}")
    if os.environ.get("STICKSLIP_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["STICKSLIP_SCREENSHOT"])


@pytest.mark.slow
def test_bad_map_file_shows_a_message(page, tmp_path):
    bad = tmp_path / "not_a_map.nc"
    bad.write_bytes(b"this is not NetCDF")
    _upload_input(page).send_keys(str(bad))
    _wait(page, lambda d: _text(d, "msg-map_file").startswith(
        "map_file not_a_map.nc: cannot read map file"), "the map file message")


@pytest.mark.slow
def test_background_map_cancel_and_tab_close(page, server):
    _wait(page, lambda d: _sss_shown(d) or False, "the first response")
    # a tuned S4 map of 100 points over 2000 s (the page's largest): ~4 min of work on 2
    # cores, so only a cancel or the closed page ends it within the waits below
    _choose(page, "strategy", "s4:")
    _type(page, "duration", "2000")
    law = get_strategy("s4").law({g: C.DEFAULT_GAINS[g] for g in get_strategy("s4").gains})
    long = SimSettings(duration=2000.0)
    _wait(page, lambda d: _sss_shown(d) == repr(float(
        simulate(100.0, 245.0, control=law, settings=long).sss)), "the s1 response")
    _find(page, "#map_tuned input").click()
    page.find_element(By.ID, "map-start").click()
    _wait(page, lambda d: _text(d, "map-progress").startswith("computing"),
          "the map started")  # (the message, if any, is shown beside the grid fields)
    # the server answers while the map runs: a slider move still updates the response
    handle = _find(page, "#wob [role='slider']")
    handle.click()
    handle.send_keys(Keys.ARROW_LEFT)
    expected = simulate(100.0, 240.0, control=law, settings=long).sss
    _wait(page, lambda d: _sss_shown(d) == repr(float(expected)), "the response during the map")
    assert _text(page, "map-progress").startswith("computing")  # still running
    page.find_element(By.ID, "map-cancel").click()
    _wait(page, lambda d: "cancelled" in _text(d, "map-progress"), "the map cancelled")
    _wait(page, lambda d: _status(server)["alive"] == 0, "the map process to end")
    # again, and this time the tab goes away: its map stops
    page.find_element(By.ID, "map-start").click()
    _wait(page, lambda d: _status(server)["running"] == 1, "the second map")
    page.get("about:blank")
    # within 60 s: the beacon did it, not the 90 s idle watchdog; cancelled, not finished
    WebDriverWait(page, 60, poll_frequency=0.2).until(
        lambda d: _status(server)["running"] == 0 and _status(server)["alive"] == 0,
        message="the closed page's map did not stop")
    assert _status(server)["states"][-2:] == ["cancelled", "cancelled"]


@pytest.mark.slow
def test_geometry_string_is_simulated_with_its_space_time_panel(page):
    from stickslip.models.parameters import Parameters
    _wait(page, lambda d: _sss_shown(d) or False, "the first response")
    _wait(page, lambda d: not _displayed(d, "space-time"), "no panel for the 2-DOF")
    _type(page, "duration", "30")  # a short horizon: 105 nodes
    _choose(page, "string", "land_well_5km")
    expected = simulate(100.0, 245.0, params=Parameters.from_toml(C.EXAMPLES / "land_well_5km.toml"),
                        settings=SimSettings(duration=30.0)).sss
    assert expected > 1.0  # stick-slip
    _wait(page, lambda d: _sss_shown(d) == repr(float(expected)), "the geometry string's run")
    assert _text(page, "sss") == f"{expected:.4f}" and _text(page, "msg-string") == ""
    _wait(page, lambda d: _displayed(d, "space-time"), "the space-time panel")
    heat = page.execute_script(
        "var t = document.querySelector('#space-time .js-plotly-plot').data[0];"
        "return [t.type, t.y.length, t.y[0], t.y[t.y.length - 1], t.x.length];")
    assert heat == ["heatmap", 105, 0, 5200, C.DISPLAY_SAMPLES + 1]
    assert "mode 1: 0.1292 Hz" in _text(page, "modes")  # as `stickslip modes`
    assert "104 elements (105 nodes)" in _text(page, "cost-note")
    _choose(page, "string", "the study's")  # back to the 2-DOF: the panel goes away
    _wait(page, lambda d: not _displayed(d, "space-time"), "no panel")


@pytest.mark.slow
def test_measured_log_severity_and_calibrated_overlay(page, tmp_path):
    from stickslip.analysis import Log, analyze
    from stickslip.analysis.synthetic import synthetic_log, write_log

    path = tmp_path / "rig.csv"
    write_log(synthetic_log(duration=60.0, sample_rate=50.0, noise_rpm=0.5), path)
    expected = analyze(Log.load(path)).sss
    _upload_input(page, "log-upload").send_keys(str(path))
    _wait(page, lambda d: _text(d, "log-numbers").startswith("rig.csv:"), "the log's numbers")
    assert f"SSS {expected:.4f}," in _text(page, "log-numbers")
    page.find_element(By.ID, "log-calibrate").click()
    _wait(page, lambda d: _text(d, "calib-numbers").startswith("calibrated at"), "calibration")
    names = page.execute_script(
        "return document.querySelector('#log .js-plotly-plot').data.map(t => t.name)")
    assert "bit (calibrated model)" in names


@pytest.mark.slow
def test_uploaded_toml_becomes_the_string(page, tmp_path):
    from stickslip.models.parameters import Parameters
    _wait(page, lambda d: _sss_shown(d) or False, "the first response")
    toml = tmp_path / "stiff.toml"
    toml.write_text("[string]\ninertia_bit = 383.0\ninertia_top = 9.58\n"
                    "natural_frequency = 1.2\ndamping_ratio = 0.25\n")
    _upload_input(page, "string-upload").send_keys(str(toml))
    expected = simulate(100.0, 245.0, params=Parameters.from_toml(toml)).sss
    _wait(page, lambda d: _sss_shown(d) == repr(float(expected)), "the uploaded string's run")
    bad = tmp_path / "bad.toml"
    bad.write_text("[string]\ninertia = 1.0\n")
    _upload_input(page, "string-upload").send_keys(str(bad))
    _wait(page, lambda d: "unknown key 'inertia'" in _text(d, "msg-string"), "the message")
    assert "uploaded bad.toml" in _text(page, "msg-string")
