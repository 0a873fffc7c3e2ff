"""stickslip compare: every strategy's map on one grid, and a scoreboard from the maps' own
arrays (issue 12, item 3)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from stickslip.sweeps import compare as C
from stickslip.control import controllers
from stickslip.sweeps import maps
from stickslip.sweeps.compare import CompareResult, run_compare
from stickslip.sweeps.maps import run_map
from stickslip.core.simulation import SimSettings
from stickslip.validation import InputError

SHORT = SimSettings(duration=40.0)
RPM = [60.0, 100.0, 140.0]          # 3 speeds x 2 weights: a swapped index cannot pass
WOB = [150.0, 280.0]
NAMES = ["s1", "s2", "s3", "s4", "imposed"]
OPTS = dict(settings=SHORT, workers=2, progress=False)


@pytest.fixture(scope="module")
def result():
    return run_compare(NAMES, RPM, WOB, **OPTS)


@pytest.mark.slow
def test_each_map_is_the_map_command_s(result):
    """A strategy with free gains is the tuned map of ``map``; imposed its imposed map."""
    assert result.strategies == NAMES
    for s in ("s1", "imposed"):
        m = run_map(s, RPM, WOB, settings=SHORT, workers=2, progress=False)
        assert result.maps[s].identical(m), s
    assert all(result.maps[s].tuned for s in NAMES[:4]) and not result.maps["imposed"].tuned


def _independent_scores(m):
    """The scoreboard recomputed from a map's arrays, written out plainly."""
    sss, status = m.sss.astype(float), np.asarray(m.status, dtype=str)
    stable = [(x < m.stable_tol) and st not in ("stalled", "infeasible")
              for x, st in zip(sss.ravel(), status.ravel()) if math.isfinite(x)]
    fin = sss[np.isfinite(sss)]
    def finite(name):
        a = np.asarray(m[name], dtype=float)
        return a[np.isfinite(a)]
    return {"stable_fraction": sum(stable) / sss.size, "max_sss": max(fin),
            "mean_sss": sum(fin) / fin.size,
            "mean_wob_kn": sum(finite("mean_wob_kn")) / finite("mean_wob_kn").size,
            "peak_top_torque_knm": max(finite("peak_top_torque_knm")),
            "rms_top_torque_knm": math.sqrt(np.mean(finite("rms_top_torque_knm") ** 2)),
            "rms_speed_error_rpm": math.sqrt(np.mean(finite("rms_speed_error_rpm") ** 2))}


def test_scoreboard_is_the_maps_own_numbers(result):
    board = result.scoreboard()
    for s in NAMES:
        want = _independent_scores(result.maps[s])
        for k, x in want.items():
            assert board[s][k] == pytest.approx(x, rel=1e-12), (s, k)
        assert np.array_equal(board[s]["sss"], result.maps[s].sss, equal_nan=True)
    # the grid's points differ, so the numbers are not trivially equal across strategies
    assert board["imposed"]["rms_speed_error_rpm"] == 0.0
    assert board["imposed"]["mean_wob_kn"] == pytest.approx(np.mean(WOB), rel=1e-12)
    assert board["imposed"]["max_sss"] > 0.5                    # stick-slip on this grid
    assert board["s1"]["rms_speed_error_rpm"] > 0.0


def test_json_shape_and_indices(result):
    d = json.loads(json.dumps(result.to_json_dict(), allow_nan=False))
    assert set(d) == {"rpm", "wob", "strategies"}
    assert d["rpm"] == RPM and d["wob"] == WOB and list(d["strategies"]) == NAMES
    for s, b in d["strategies"].items():
        assert set(b) == {*C.SCORE_KEYS, "sss"}
        assert len(b["sss"]) == len(WOB) and all(len(r) == len(RPM) for r in b["sss"])
        m = result.maps[s]
        for i, w in enumerate(WOB):
            for j, r in enumerate(RPM):
                assert b["sss"][i][j] == m.dataset["sss"].sel(wob=w, rpm=r).item()
        assert b["sss"] == maps.MapResult.to_json_dict(m)["sss"]  # as map --json


@pytest.mark.parametrize("names,match", [
    ("s1,bogus", "strategies must be one of"), (["s1", "s1"], "s1 is given twice"),
    ("", "one or more names"), ([], "one or more names"), (["s1", 3], "one or more names"),
    (7, "must be a list")])
def test_bad_strategy_names(names, match):
    with pytest.raises(InputError, match=match):
        run_compare(names, RPM, WOB, **OPTS)


def test_names_come_from_the_registry(monkeypatch):
    """A strategy registered by another module (here one without free gains) is accepted
    and runs at its rule, untuned; nothing in compare lists the names."""
    rule = controllers.Strategy("rule0", (), (), "none", "top_rms", "no free gains")
    monkeypatch.setitem(controllers.STRATEGIES, "rule0", rule)
    monkeypatch.setattr(maps, "STRATEGY_NAMES", ("imposed", *controllers.STRATEGIES))
    r = run_compare(["rule0"], RPM[:1], WOB[:1], **OPTS)
    assert not r.maps["rule0"].tuned and r.maps["rule0"].strategy == "rule0"


def test_save_load_round_trip(result, tmp_path):
    d = result.save(tmp_path / "cmp")
    assert sorted(p.name for p in d.iterdir()) == sorted(
        ["compare.json", *(C.map_file(s) for s in NAMES)])
    back = CompareResult.load(d)
    assert back.strategies == NAMES
    assert all(back.maps[s].identical(result.maps[s]) for s in NAMES)
    assert json.loads((d / "compare.json").read_text()) == json.loads(
        json.dumps(result.to_json_dict()))


def test_an_old_map_file_is_refused_by_name(result, tmp_path):
    d = result.save(tmp_path / "old")
    m = maps.MapResult(result.maps["s1"].dataset.drop_vars(["mean_wob_kn"]))
    m.save(d / C.map_file("s1"))
    with pytest.raises(InputError, match="has no mean_wob_kn"):
        CompareResult.load(d)


@pytest.mark.slow
def test_cli_small_grid(tmp_path):
    out = tmp_path / "cmp"
    args = [sys.executable, "-m", "stickslip.cli", "compare", "--strategies", "s1,imposed",
            "--rpm", "60:140:3", "--wob", "150:280:2", "--duration", "40", "--json",
            "--out", str(out), "--workers", "2"]
    p = subprocess.run(args, capture_output=True, text=True, timeout=600,
                       stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert list(d["strategies"]) == ["s1", "imposed"]
    # progress: one line as each strategy starts and ends, on stderr only
    assert [ln.split()[1] for ln in p.stderr.splitlines() if ln.startswith("compare:")] == \
        ["s1", "s1", "imposed", "imposed"]
    assert sorted(x.name for x in out.iterdir()) == ["compare.json", "compare.png",
                                                     "map_imposed.nc", "map_s1.nc"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cmp"]     # nothing elsewhere
    assert json.loads((out / "compare.json").read_text()) == d
    api = run_compare(["s1", "imposed"], RPM, WOB, **OPTS).to_json_dict()
    assert d == json.loads(json.dumps(api))                 # the CLI is the API's
    # the text table: one row per strategy
    t = subprocess.run(args[:-5] + ["--workers", "2"], capture_output=True, text=True,
                       timeout=600, stdin=subprocess.DEVNULL, cwd=tmp_path)
    rows = [ln.split()[0] for ln in t.stdout.splitlines()[2:4]]
    assert t.returncode == 0 and rows == ["s1", "imposed"]
