"""The HTML report renders in a real headless browser (Debian's chromium; skipped without it)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from stickslip.plotting.figures import plot_bit_rock
from stickslip.models.parameters import Parameters
from stickslip.study.report import Figure, Heading, Para, Report, Table, to_html, to_markdown

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]


def _report(tmp_path):
    plot_bit_rock(Parameters().bit_rock, path=tmp_path / "fig.png")
    r = Report("Test report").add(Heading("Section"), Para("Some `code` & <text>."),
                                   Figure("fig.png", "Figure 1. A curve."),
                                   Table(["a", "b"], [["1", "2"]], caption="Table 1."))
    (tmp_path / "report.html").write_text(to_html(r, tmp_path))
    (tmp_path / "report.md").write_text(to_markdown(r))
    return tmp_path / "report.html"


def test_html_escapes_and_embeds(tmp_path):
    html = _report(tmp_path).read_text()
    assert "&lt;text&gt;" in html and "<code>code</code>" in html
    assert html.count("data:image/png;base64,") == 1
    md = (tmp_path / "report.md").read_text()
    assert "![Figure 1. A curve.](fig.png)" in md and "| a | b |" in md


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")),
                    reason="Debian's chromium is not installed")
@pytest.mark.slow
def test_report_renders_in_headless_chromium(tmp_path):
    html = _report(tmp_path)
    # the page's folder is moved away: an embedded figure still renders, a linked one would not
    png = tmp_path / "shot.png"
    (tmp_path / "fig.png").unlink()
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "check_report_browser.py"),
                        str(html), "--png", str(png)], capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stdout + p.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.skipif(not (shutil.which("chromium") or shutil.which("chromium-browser")),
                    reason="Debian's chromium is not installed")
@pytest.mark.slow
def test_browser_check_catches_a_figure_that_does_not_decode(tmp_path):
    html = _report(tmp_path)
    (tmp_path / "fig.png").write_bytes(b"not a png" * 50)
    html.write_text(to_html(Report("Broken").add(Figure("fig.png", "broken")), tmp_path))
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "check_report_browser.py"),
                        str(html), "--png", str(tmp_path / "shot.png")],
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 1, p.stdout + p.stderr
