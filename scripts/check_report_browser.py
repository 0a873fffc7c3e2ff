"""Open a reproduction's report.html in headless Chromium and save a screenshot.

    python scripts/check_report_browser.py results/report.html [--png shot.png]

Needs Debian's chromium (`apt-get install chromium`). Exits 1 if the page renders blank or
no figure decodes (share of coloured pixels over the rows the content spans: text and
broken-image placeholders are grey, so a report whose embedded figures fail has none). Prints the
screenshot path for a person to look at.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars"]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html: Path, png: Path, width=1000, height=9000) -> None:
    exe = chromium()
    if exe is None:
        raise SystemExit("chromium not found: apt-get install chromium")
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([exe, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
                        f"--screenshot={png}", html.resolve().as_uri()],
                       check=True, capture_output=True, timeout=120)


def colour_fraction(png: Path) -> float:
    """Share of strongly coloured pixels within the rows the page's content spans. Text and
    a broken-image placeholder are grey; only decoded figures bring colour (blank page: 0)."""
    import matplotlib.image as mpimg
    img = mpimg.imread(png)[..., :3]
    rows = np.nonzero((img.mean(axis=-1) < 0.95).any(axis=1))[0]
    if rows.size == 0:
        return 0.0
    part = img[rows[0]:rows[-1] + 1]
    return float(((part.max(axis=-1) - part.min(axis=-1)) > 0.3).mean())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("html", type=Path)
    p.add_argument("--png", type=Path, default=None)
    a = p.parse_args(argv)
    png = a.png or a.html.with_name("report_screenshot.png")
    screenshot(a.html, png)
    colour = colour_fraction(png)
    print(f"{png}: {100 * colour:.2f} % of the page is figure colour")
    return 0 if colour > 1e-3 else 1


if __name__ == "__main__":
    sys.exit(main())
