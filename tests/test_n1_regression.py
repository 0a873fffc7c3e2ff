"""The study's lumped string (the chain's N = 1 case) gives today's numbers: SSS, status,
period, stick fraction and step counts of imposed-speed and S1-S4 cases, a tuning and a
small map, frozen in tests/data/n1_regression.json before the N-node engine was written
(tests/data/make_n1_regression.py, on commit 82d45e8)."""
import json
import math
from pathlib import Path

import pytest


import sys
sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
import make_n1_regression as M  # noqa: E402

FROZEN = json.loads((Path(__file__).resolve().parent / "data" / "n1_regression.json").read_text())
CASES = dict(M.cases())


def _close(a, b, tol):
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=tol, abs_tol=tol)


@pytest.mark.parametrize("label", sorted(CASES))
def test_lumped_cases_match_the_frozen_numbers(label):
    got = M.run_case(CASES[label])
    want = FROZEN["cases"][label]
    assert got["status"] == want["status"]
    assert got["steps"] == want["steps"]
    for key in ("sss", "period_s", "stick_fraction", "bit_rpm_mean"):
        for g, w in zip(got[key], want[key]):
            assert _close(g, w, 1e-9), (key, got[key], want[key])


def test_tuning_and_map_match_the_frozen_numbers():
    t = M.run_tune()
    assert t["gains"] == FROZEN["tune_s2"]["gains"]
    assert _close(t["cost"], FROZEN["tune_s2"]["cost"], 1e-9)
    m = M.run_small_map()
    assert m["status"] == FROZEN["map_s1"]["status"]
    for rg, rw in zip(m["sss"], FROZEN["map_s1"]["sss"]):
        assert all(_close(g, w, 1e-9) for g, w in zip(rg, rw))
