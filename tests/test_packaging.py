"""The package as a user's ``pip install .`` (not editable) installs it: the files it reads at
run time are inside it (the explorer's example strings)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, stickslip
from stickslip.app import compute as C
from stickslip.parameters import Parameters
land = C.load_string("example:land_well_5km.toml")
print(json.dumps({"package": stickslip.__file__, "examples": [p.name for p in C.examples()],
                  "elements": land.chain().elements,
                  "study": C.load_string("example:study.toml") == Parameters()}))
"""


@pytest.mark.slow
def test_a_non_editable_install_ships_the_example_strings(tmp_path):
    # a copy of the sources, so that the build writes nothing into the repository
    src = tmp_path / "src_copy"
    shutil.copytree(ROOT / "src", src / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "*.nb?"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                          "--no-build-isolation", "--target", str(target), str(src)],
                         capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr
    env = dict(os.environ, PYTHONPATH=str(target))
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(got["package"]).is_relative_to(target)
    shipped = sorted(p.name for p in (ROOT / "examples").glob("*.toml"))
    assert len(shipped) >= 5
    assert got["examples"] == shipped
    assert got["elements"] == 104   # land_well_5km.toml: 5000 m + 200 m at 50 m elements
    assert got["study"] is True   # the shipped study.toml is the study's calibration
