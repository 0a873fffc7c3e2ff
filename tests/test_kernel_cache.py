"""The compiled kernels' cache (stickslip.engine.cache) is keyed by the source of every file
that can go into a kernel: an edit of a part in another file than the kernel's entry point
gives a new cache folder and a new result, never the stale kernel."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "stickslip"

#: a lumped string under imposed speed in stick-slip, 5 s: its SSS and peak bit speed
RUN = """
import json
from stickslip.core.simulation import SimSettings, simulate
from stickslip.engine.cache import cache_dir
r = simulate(60.0, 245.0, settings=SimSettings(duration=5.0, window_start=0.0))
print(json.dumps({"sss": r.sss, "wmax": r.bit_rpm_max, "dir": str(cache_dir()),
                  "file": __import__("stickslip").__file__}))
"""


def _run(pkg_root: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(pkg_root), "STICKSLIP_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True,
                         check=True, timeout=600)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_editing_a_part_in_a_copy_of_the_package_changes_the_result(tmp_path):
    """Also: an index the process cannot read (pickled by a copy of the package imported
    under another name: it names modules this process cannot import; or cut short by a
    crash) is a miss: the kernel compiles instead of failing, and the index is replaced
    by a readable one."""
    import pickle

    import numba
    root = tmp_path / "src"
    shutil.copytree(SRC, root / "stickslip", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first = _run(root, cache)
    assert Path(first["file"]).is_relative_to(root)  # the copy runs, not the install
    again = _run(root, cache)                        # unchanged: the same kernel, from disk
    assert again == first

    indexes = sorted(Path(first["dir"]).glob("*.nbi"))
    assert indexes
    foreign = pickle.dumps(numba.__version__) + b"cno_such_module\nThing\n."
    for index in indexes:
        index.write_bytes(foreign)
    assert _run(root, cache) == first
    for index in indexes:
        assert index.read_bytes() != foreign

    # the bit law's tanh, called by the kernel from another file: tanh x -> 1.02 tanh x
    law = root / "stickslip" / "parts" / "bitlaws" / "tanh_rational.py"
    text = law.read_text()
    old = "return math.copysign(1.0 - 2.0 / (math.exp(2.0 * abs(x)) + 1.0), x)"
    assert text.count(old) == 1
    law.write_text(text.replace(old, "return 1.02 * " + old.removeprefix("return ")))
    edited = _run(root, cache)
    assert edited["dir"] != first["dir"]
    assert edited["sss"] != first["sss"]
    # a stronger bit torque brakes the bit: a lower peak speed after the slip
    assert edited["wmax"] < first["wmax"]

