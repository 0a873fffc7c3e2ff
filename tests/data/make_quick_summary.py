"""Regenerate tests/data/quick_summary.json, the stored result of `stickslip reproduce
--quick` that tests/test_reproduce.py compares a fresh run against.

Run it (from the repository root) after a change that is meant to move the results:

    .venv/bin/python tests/data/make_quick_summary.py

and commit the file with the change that explains it.
"""
import shutil
import tempfile
from pathlib import Path

from stickslip.study.reproduce import run_reproduce

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        run_reproduce(Path(d) / "out", quick=True, seed=0, progress=False)
        shutil.copyfile(Path(d) / "out" / "summary.json", HERE / "quick_summary.json")
    print(f"wrote {HERE / 'quick_summary.json'}")
