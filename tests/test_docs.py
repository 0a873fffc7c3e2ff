"""The documentation: the site builds with warnings as errors (a broken reference, a
docstring that is not valid reST, a public function of the API reference without a
docstring, a tutorial cell that raises), its tutorials executed with their figures; and
what users read carries no process words (issue numbers, the history of the build)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ("reproduce", "maps", "tuning", "geometry", "logs", "uncertainty", "cluster",
             "explorer")


@pytest.mark.slow
def test_the_docs_build_with_warnings_as_errors_and_run_their_tutorials(tmp_path):
    out = tmp_path / "html"
    p = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                        "html", "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(out)],
                       capture_output=True, text=True, timeout=1800, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-4000:]
    for name in TUTORIALS:
        assert "Traceback" not in (out / "tutorials" / f"{name}.html").read_text(), name
    # the executed tutorials' figures are in the pages (matplotlib's PNG output)
    for name in ("maps", "tuning", "geometry", "logs", "uncertainty", "cluster"):
        page = (out / "tutorials" / f"{name}.html").read_text()
        assert re.search(r'<img[^>]+src="\.\./_images/[0-9a-f]+[^"]*\.png"', page), name
    api = (out / "api.html").read_text()
    for name in ("sweeps.maps.run_map", "core.simulation.simulate_batch",
                 "sweeps.compare.run_compare", "analysis.calibration.calibrate",
                 "models.parameters.Parameters"):
        assert f'id="stickslip.{name}"' in api, name


#: what users read: the package, the docs, the examples, the README
READ = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
        *sorted((ROOT / "docs").glob("*.py")), *sorted((ROOT / "src" / "stickslip").rglob("*.py")),
        *sorted((ROOT / "src" / "stickslip" / "data").rglob("*.toml"))]


def test_no_issue_numbers_or_build_history_in_what_users_read():
    words = re.compile(r"\bissues? #?\d+|\bthe (first|second) adversarial run\b", re.I)
    found = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
             for p in READ for i, line in enumerate(p.read_text().splitlines(), 1)
             if words.search(line)]
    assert not found, "\n".join(found[:20])
