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


# --- the field controllers by their rule, given gains, and a compare that keeps its work ----

def test_pi_runs_by_its_rule_and_pi_tuned_searches_its_gains():
    r = run_compare(["pi", "pi-tuned"], RPM[:2], WOB[:1], **OPTS)
    rule = run_map("pi", RPM[:2], WOB[:1], settings=SHORT, gains={}, progress=False)
    assert not r.maps["pi"].tuned and r.maps["pi"].identical(rule)
    tuned = r.maps["pi-tuned"]
    assert tuned.tuned and set(tuned.gains) == {"Kp", "Ki"}
    assert np.all(np.isfinite(np.asarray(tuned.dataset["cost"])))
    with pytest.raises(InputError, match="pi runs by its rule; tune pi-tuned"):
        from stickslip.sweeps.tuning import tune
        tune("pi", 60.0, 150.0, settings=SHORT)


def test_given_gains_run_that_strategy_at_them():
    given = {"s1": {"kP": 1e4, "kD": 300.0}, "pi": {"Kp": 3e4, "Ki": 1.5e4}}
    r = run_compare(["s1", "pi", "imposed"], RPM, WOB, gains=given, **OPTS)
    for name, g in given.items():
        m = run_map(name, RPM, WOB, settings=SHORT, gains=g, progress=False)
        assert not r.maps[name].tuned and r.maps[name].identical(m), name
    # the rig's PI as set: Ki beyond the tuner's bound (1e4) is a gain a rig may have
    assert json.loads(r.maps["pi"].dataset.attrs["gains"]) == given["pi"]


@pytest.mark.parametrize("gains,match", [
    ({"s3": {"kP": 1.0}}, "'s3' is not among the strategies compared"),
    ({"imposed": {}}, "imposed has no controller"),
    ({"s1": {"kP": 1e4}}, "missing gain 'kD'"),
    ({"pi": {"Kp": 1e4, "Ki": -1.0}}, r"Ki must be in \[0, 1e\+08\]"),
    ([("s1", {})], "a mapping")])
def test_bad_given_gains(gains, match):
    with pytest.raises(InputError, match=match):
        run_compare(["s1", "pi", "imposed"], RPM, WOB, gains=gains, **OPTS)


def test_an_interrupted_compare_resumes_without_redoing_finished_work(result, tmp_path,
                                                                      monkeypatch):
    """Ctrl-C in the second strategy's map after 2 of its 6 tuned points: the first map's
    file and the second's checkpoint stay; the rerun runs neither the first map nor the
    finished points again, and equals an uninterrupted compare."""
    real = C.run_map
    calls = []

    def interrupting(name, *a, **kw):
        calls.append(name)
        if name == "s1":
            kw["on_chunk"] = maps_interrupt_after(2)
        return real(name, *a, **kw)

    out = tmp_path / "cmp"
    monkeypatch.setattr(C, "run_map", interrupting)
    with pytest.raises(maps.MapInterrupted) as e:
        run_compare(["imposed", "s1"], RPM, WOB, out=out, **OPTS)
    assert e.value.done == 2 and (out / "map_s1.nc.ckpt").is_file()
    assert (out / "map_imposed.nc").is_file() and not (out / "map_s1.nc").exists()
    seen = []

    def recording(name, *a, **kw):
        calls.append(name)
        kw["on_chunk"] = lambda done, total: seen.append(done)
        return real(name, *a, **kw)

    monkeypatch.setattr(C, "run_map", recording)
    again = run_compare(["imposed", "s1"], RPM, WOB, out=out, **OPTS)
    assert calls == ["imposed", "s1", "s1"] and seen == [3, 4, 5, 6]
    for s in ("imposed", "s1"):   # the same map; its file adds the request's fingerprint
        got, want = again.maps[s].dataset, result.maps[s].dataset
        assert got.equals(want), s
        assert {k: x for k, x in got.attrs.items() if k != "compare_fingerprint"} == \
            want.attrs, s
    # a third run keeps both; a changed request runs again
    calls.clear()
    run_compare(["imposed", "s1"], RPM, WOB, out=out, **OPTS)
    assert calls == []
    run_compare(["imposed"], RPM, WOB, out=out, init="steady", **OPTS)
    assert calls == ["imposed"]


def maps_interrupt_after(n):
    def cb(done, total):
        if done >= n:
            raise KeyboardInterrupt
    return cb


@pytest.mark.slow
def test_sigterm_keeps_a_compares_work_and_the_rerun_resumes(tmp_path):
    """`kill` (SIGTERM) of a running compare: exit status 143, the finished map and the
    running one's checkpoint kept; the rerun says the finished map is kept and completes."""
    import signal
    import time
    out = tmp_path / "cmp"
    args = [sys.executable, "-m", "stickslip.cli", "compare", "--strategies", "imposed,s1",
            "--rpm", "40:160:6", "--wob", "100:300:6", "--out", str(out), "--workers", "1"]
    p = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    ck = out / "map_s1.nc.ckpt"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        if ck.is_file() and json.loads(ck.read_text() or "{}").get("points"):
            break
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    assert (out / "map_imposed.nc").is_file() and ck.is_file()
    kept = len(json.loads(ck.read_text())["points"])
    assert 1 <= kept < 36 and f"{kept} of 36 points kept" in err
    q = subprocess.run(args, capture_output=True, text=True, timeout=600,
                       stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert q.returncode == 0, q.stderr
    assert "compare: imposed (1/2) kept from" in q.stderr and not ck.exists()


def test_stalled_points_are_counted_apart_and_never_as_cures():
    """ZTorque from rest over 30 s on a 3 x 3 grid: most points stall (the bit has not
    broken free yet: a small SSS). They are not stable, are counted in stalled_fraction,
    and do not enter max and mean SSS, which are over the points whose bit turns."""
    rpm, wob = [60.0, 100.0, 140.0], [150.0, 220.0, 290.0]
    r = run_compare(["ztorque"], rpm, wob, settings=SimSettings(duration=30.0), workers=2,
                    progress=False)
    m = r.maps["ztorque"]
    status = np.asarray(m.status).astype(str)
    stalled = status == "stalled"
    assert 0 < stalled.sum() < stalled.size
    b = r.scoreboard("ztorque")
    assert b["stalled_fraction"] == stalled.mean()
    turning = np.asarray(m.sss, float)[~stalled]
    assert b["max_sss"] == turning.max() and b["mean_sss"] == pytest.approx(turning.mean(),
                                                                             rel=1e-15)
    assert b["stable_fraction"] <= 1.0 - b["stalled_fraction"]
    assert list(r.to_json_dict()["strategies"]["ztorque"])[:3] == \
        ["stable_fraction", "stalled_fraction", "max_sss"]


def test_an_empty_out_is_refused_not_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match="--out must be a folder path, got ''"):
        run_compare(["imposed"], RPM[:1], WOB[:1], out="", **OPTS)
    p = subprocess.run([sys.executable, "-m", "stickslip.cli", "compare", "--strategies",
                        "imposed", "--out", "", "--rpm", "60:60:1", "--wob", "150:150:1"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 2 and "--out must be a folder path" in p.stderr
    assert list(tmp_path.iterdir()) == []
