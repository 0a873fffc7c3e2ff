"""Slider-to-update latency of `stickslip explore` (not a test): medians of repeats.

1. the server's work for one slider move at the study's point (2-DOF, imposed speed and s1):
   validate the page's values, simulate 200 s recorded at 2000 samples, build the Plotly
   figure and encode it as JSON, as the response callback and Dash do;
2. the round trip in headless chromium: press an arrow key on the rpm slider, wait until
   the SSS shown changes (request, callback, response, redraw).
Needs the app extra, Debian's chromium and chromium-driver (for 2).
Run: .venv/bin/python benchmarks/bench_explore.py [--moves 15]
"""
import argparse
import json
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request

from plotly.io.json import to_json_plotly

from stickslip.app import compute as C
from stickslip.app.callbacks import response_figure
from stickslip.models.parameters import Parameters

PAGE = dict(rpm=100, wob=245, init="rest", duration="200", window_start="", kP="1e4",
            kD="100", kW="10")


def server_side(strategy, repeats=20):
    def once(rpm):
        p = C.read_point(dict(PAGE, rpm=rpm, strategy=strategy), Parameters())
        run = C.simulate_point(p)
        to_json_plotly(response_figure(run))  # as Dash encodes it
        C.command_line(p)
    once(100)  # warm-up (compilation)
    ts = []
    for k in range(repeats):
        t0 = time.perf_counter()
        once(90 + k)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def browser_round_trip(moves):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/"
    proc = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "explore", "--no-browser",
                             "--port", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    profile = tempfile.mkdtemp()
    drv = None
    try:
        for _ in range(600):
            try:
                with urllib.request.urlopen(url + "_stickslip/status", timeout=2) as r:
                    if json.loads(r.read())["warm"]:
                        break
            except OSError:
                pass
            time.sleep(0.2)
        opts = webdriver.ChromeOptions()
        opts.binary_location = shutil.which("chromium")
        for f in ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1400,1900",
                  f"--user-data-dir={profile}"]:
            opts.add_argument(f)
        drv = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
        drv.get(url)
        shown = lambda: drv.find_element(By.ID, "sss-value").get_attribute("textContent")  # noqa: E731
        WebDriverWait(drv, 120, 0.01).until(lambda d: shown())
        handle = drv.find_element(By.CSS_SELECTOR, "#rpm [role='slider']")
        handle.click()
        WebDriverWait(drv, 60, 0.01).until(lambda d: shown() and not d.find_element(
            By.ID, "busy").get_attribute("textContent"))
        ts = []
        for _ in range(moves):
            before = shown()
            t0 = time.perf_counter()
            handle.send_keys(Keys.ARROW_RIGHT)
            WebDriverWait(drv, 60, 0.005).until(lambda d: shown() not in ("", before))
            ts.append(time.perf_counter() - t0)
            time.sleep(0.3)
        return statistics.median(ts), max(ts)
    finally:
        if drv is not None:
            drv.quit()
        proc.terminate()
        proc.wait(30)
        shutil.rmtree(profile, ignore_errors=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--moves", type=int, default=15)
    a = ap.parse_args()
    for s in ("imposed", "s1"):
        print(f"server side, study point, {s}: {1e3 * server_side(s):.0f} ms (median of 20)")
    if shutil.which("chromium") and shutil.which("chromedriver"):
        med, worst = browser_round_trip(a.moves)
        print(f"browser round trip, slider move to SSS shown: {1e3 * med:.0f} ms median, "
              f"{1e3 * worst:.0f} ms worst of {a.moves}")
    else:
        print("browser round trip: skipped (no chromium / chromedriver)")
