"""Gain tuning (docs/model.md §8): the cost, bounds, reproducibility, multi-start, warm-started grids
and the ``stickslip tune`` CLI."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip.engine import kernel as K
from stickslip.engine import run as R
from stickslip.sweeps import tuning as T
from stickslip import validation as v
from stickslip.control.controllers import STRATEGIES, get_strategy
from stickslip.models.systems import RPM
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, simulate

#: a shorter horizon where the property tested does not depend on it
SHORT = SimSettings(duration=40.0)


def cost_function(strategy, rpm, wob, settings=SHORT, init="rest", **kw):
    return T.CostFunction(get_strategy(strategy), np.atleast_1d(rpm), np.atleast_1d(wob),
                          params=Parameters(), settings=settings, init=init, **kw)


@pytest.mark.parametrize("strategy", ["s1", "s3"])
def test_cost_is_the_spec_formula_on_the_recorded_series(strategy):
    """J from the engine's online sums equals J computed from a finely sampled series."""
    s = get_strategy(strategy)
    g = {"kP": 2e4, "kD": 300.0, "kW": 40.0}
    g = {k: g[k] for k in s.gains}
    rpm, wob = 100.0, 200.0
    c = cost_function(strategy, rpm, wob)
    j = c([0], c.unit([[g[k] for k in s.gains]]))[0]
    r = simulate(rpm, wob, control=s.law(g), settings=SHORT, sample_interval=5e-4)
    w_ref = rpm * RPM
    e2 = (w_ref - r.series["top_speed"]) ** 2
    rms = np.sqrt(np.trapezoid(e2, r.t) / SHORT.duration)
    win = r.t >= SHORT.window
    bit = np.ptp(r.series["bit_speed"][win])
    expect = rms + (bit if s.cost == "top_rms_bit_range" else 0.0)
    # the cost run's RK4 step is ~20x the sampled run's: they agree to the step's accuracy
    assert j == pytest.approx(expect, rel=5e-4)
    assert rms > 0.01 and (strategy == "s1" or bit > 0.01)  # both terms matter here


def test_unit_cube_maps_exactly_onto_the_bounds():
    c = cost_function("s4", 100, 245)
    b = np.array(get_strategy("s4").bounds())
    np.testing.assert_array_equal(c.gains(np.zeros((1, 5)))[0], b[:, 0])
    np.testing.assert_array_equal(c.gains(np.ones((1, 5)))[0], b[:, 1])
    np.testing.assert_array_equal(c.gains(np.array([[-3, 2, 0.5, 1.5, -1e-9]]))[0],
                                  [0.0, 1e5, 500.0, 1e3, 0.0])
    np.testing.assert_allclose(c.unit(c.gains(np.full((1, 5), 0.3))), 0.3, rtol=1e-14)


def test_diverged_run_costs_a_finite_penalty(monkeypatch):
    real = R.run

    def diverging(prep, tol, idx=None, **kw):  # the engine's run, its first case diverged
        out, st, rec = real(prep, tol, idx, **kw)
        for a in out.values():
            a[0] = np.nan
        st[0] = K.ST_DIVERGED
        return out, st, rec

    monkeypatch.setattr(R, "run", diverging)
    c = cost_function("s3", 100, 245)
    j = c([0, 0], [[0.1, 0.1, 0.0], [0.5, 0.5, 0.1]])
    assert j[0] == T.PENALTY and np.isfinite(j[1]) and j[1] < 100
    assert c.record(0, [0.1, 0.1, 0.0])["status"] == "diverged"


def test_steady_start_without_proportional_gain_is_infeasible():
    c = cost_function("s1", 100, 245, init="steady")
    j = c([0, 0], [[0.0, 0.5], [0.1, 0.5]])
    assert j[0] == T.PENALTY and j[1] < 10
    assert c.record(0, [0.0, 0.5])["status"] == "no_equilibrium"
    assert c.evaluations[0] == 2


def test_cache_counts_each_case_once():
    c = cost_function("s1", [100, 60], [245, 245])
    c([0, 0, 1], [[0.2, 0.2], [0.2, 0.2], [0.2, 0.2]])
    c([0, 1], [[0.2, 0.2], [0.3, 0.3]])
    assert list(c.evaluations) == [1, 2] and c.calls == 2


@pytest.mark.parametrize("strategy", ["s1", "s4"])
def test_cost_cutoff_stops_a_run_only_once_its_cost_provably_exceeds_it(strategy):
    """With a cutoff below a case's cost the run stops early with a bound in (cutoff, J];
    with a cutoff above it the run is untouched (the same cost to the last bit)."""
    s = get_strategy(strategy)
    u = np.full((1, len(s.gains)), 0.3)
    j = cost_function(strategy, 100, 245)([0], u)[0]
    for frac in (0.2, 0.9, 0.999):
        c = cost_function(strategy, 100, 245)
        lb = c([0], u, cutoff=[frac * j])[0]
        r = c.record(0, u)
        assert r["status"] == "exceeded" and not r["exact"] and np.isnan(r["sss"])
        assert frac * j < lb <= j
        assert c([0], u, cutoff=[0.5 * frac * j])[0] == lb and c.evaluations[0] == 1
        # a request with a higher cutoff than the bound answers is run again
        assert c([0], u, cutoff=[1.01 * j])[0] == j and c.evaluations[0] == 2
        assert c.record(0, u)["exact"]
    c = cost_function(strategy, 100, 245)
    assert c([0], u, cutoff=[1.0001 * j])[0] == j and c.record(0, u)["status"] != "exceeded"


def test_engine_cutoff_stops_later_for_a_higher_cutoff_and_bounds_the_cost():
    """Run the engine directly: the stop time grows with the cutoff, the bound at the stop is
    above the cutoff and below the full run's cost; without the case's ``cut`` flag its
    cutoff is ignored."""
    from stickslip.core.metrics import summarize
    from stickslip.core.simulation import prepare
    law = get_strategy("s3").law({"kP": 3e4, "kD": 300.0, "kW": 300.0})
    cases = prepare(np.full(4, 100.0), np.full(4, 245.0), controls=[law] * 4,
                    params=Parameters(), settings=SHORT)
    (idx, prep), = cases.groups
    tol = (SHORT.settle_tol, SHORT.settle_hold, SHORT.cycle_tol)
    out, st, _ = R.run(prep, tol, [0])
    s = summarize(out, [K.STATUS[x] for x in st], prep.w_ref[:1], SHORT)
    j = s["rms_top_error"][0] + s["bit_range"][0]
    fracs = np.array([0.9, 0.95, 0.99, 2.0])  # the RMS term is mostly the start-up
    cut = prep.with_case(cut=np.array([1, 1, 1, 0]), jcut=fracs * j, jbit=np.ones(4))
    out2, st2, _ = R.run(cut, tol)
    assert list(st2) == [K.ST_EXCEEDED] * 3 + [st[0]]  # the 4th has no cut flag
    for k in K.OUT:
        np.testing.assert_array_equal(out2[k][3], out[k][0])
    t_stop = out2["t_stop"][:3]
    assert np.all(np.diff(t_stop) > 0) and t_stop[-1] < SHORT.duration
    wmin, wmax = out2["wmin"][:3], out2["wmax"][:3]
    rng = np.where(wmax >= wmin, wmax - wmin, 0.0)
    lb = np.sqrt(out2["e2"][:3] / SHORT.duration) + rng
    assert np.all(lb > fracs[:3] * j) and np.all(lb <= j)


@pytest.mark.parametrize("strategy", ["s2", "s4"])
def test_tuning_with_the_cutoff_equals_tuning_without_it(strategy):
    """The cutoff only skips the rest of runs that cannot be accepted: every decision of the
    search, and so the result, is the same."""
    kw = dict(settings=SHORT, starts=3, seed=5)
    a = T.tune(strategy, 70, 260, options={"cutoff": False}, **kw)
    b = T.tune(strategy, 70, 260, **kw)
    assert a.gains == b.gains and a.cost == b.cost and a.history == b.history
    assert a.sss == b.sss and a.status == b.status
    assert abs(a.evaluations - b.evaluations) <= 0.05 * a.evaluations  # reruns only


@pytest.mark.parametrize("warm", [False, True])
def test_tuned_grid_with_the_cutoff_equals_the_grid_without_it(warm):
    kw = dict(settings=SHORT, starts=2, seed=3, warm_start=warm)
    rpm, wob = [60.0, 140.0, 60.0, 140.0], [150.0, 150.0, 280.0, 280.0]
    a = T.tune_grid("s3", rpm, wob, options={"cutoff": False}, **kw)
    b = T.tune_grid("s3", rpm, wob, **kw)
    for g in a["gains"]:
        np.testing.assert_array_equal(a["gains"][g], b["gains"][g])
    for k in ("cost", "sss", "stick_fraction"):
        np.testing.assert_array_equal(a[k], b[k])
    assert list(a["status"]) == list(b["status"]) and "exceeded" not in b["status"]


def test_starts_include_the_spec_guess_and_are_seeded():
    c = cost_function("s4", 100, 245)
    X, warm = T.start_points(c, 5, seed=7)
    np.testing.assert_allclose(c.gains(X[:1])[0], [1e4, 0.0, 100.0, 0.0, 0.0])
    assert X.shape == (5, 5) and not warm.any()
    X2, _ = T.start_points(c, 5, seed=7)
    X3, _ = T.start_points(c, 5, seed=8)
    np.testing.assert_array_equal(X, X2)
    assert not np.allclose(X[1:], X3[1:])
    # a given initial guess (a warm start) takes the study guess's place
    Xw, warm = T.start_points(c, 5, seed=7, x0={"kP1": 1, "kP2": 2, "kD1": 3, "kD2": 4, "kW": 5})
    np.testing.assert_allclose(c.gains(Xw[:1])[0], [1, 2, 3, 4, 5])
    assert list(warm) == [True, False, False, False, False]
    np.testing.assert_array_equal(Xw[1:], X[1:])


def test_tune_is_reproducible_and_independent_of_workers():
    kw = dict(settings=SHORT, starts=3, seed=11)
    a = T.tune("s2", 80, 200, workers=1, **kw)
    b = T.tune("s2", 80, 200, workers=2, **kw)
    assert a.to_dict() == b.to_dict()
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as ex:
        c = T.tune("s2", 80, 200, executor=ex, **kw)
    assert c.to_dict() == a.to_dict()


@pytest.mark.parametrize("strategy", sorted(k for k, s in STRATEGIES.items() if s.tuned))
def test_tune_stays_in_bounds_and_beats_the_initial_guess(strategy):
    s = get_strategy(strategy)
    r = T.tune(strategy, 100, 245, settings=SHORT, starts=2, seed=1,
               options={"xtol": 1 / 64})
    b = dict(zip(s.gains, s.bounds()))
    assert set(r.gains) == set(s.gains)
    assert all(b[g][0] <= x <= b[g][1] for g, x in r.gains.items())
    guess = T.initial_guess(s)
    c = cost_function(strategy, 100, 245)
    j0 = c([0], c.unit([[guess[g] for g in s.gains]]))[0]
    assert r.cost < 0.9 * j0
    # the reported cost and metrics are those of a run with the reported gains
    run = simulate(100, 245, control=s.law(r.gains), settings=SHORT, record=False)
    j = run.rms_top_error + (run.bit_range if s.cost == "top_rms_bit_range" else 0.0)
    assert r.cost == pytest.approx(j, rel=1e-9) and r.sss == pytest.approx(run.sss, rel=1e-9)
    assert r.status == run.status and 0 < r.evaluations <= T.DEFAULT_OPTIONS["max_evals"]


def test_every_evaluated_candidate_is_inside_the_cube():
    c = cost_function("s3", 60, 245)
    opts = T._check_options({"xtol": 1 / 32})
    groups = T._groups_for(c, [0], 4, 3, opts, {})
    T._pattern_search(c, groups, opts)
    U = np.array([np.frombuffer(k[1]) for k in c.cache])
    assert U.shape[0] == c.evaluations[0] > 10
    assert U.min() >= 0.0 and U.max() <= 1.0
    assert (U == 1).any()  # the search reaches the upper faces, where optima lie


def test_tune_grid_without_warm_start_equals_tune_per_point():
    rpm, wob = np.array([60.0, 140.0]), np.array([245.0, 150.0])
    calls = []
    g = T.tune_grid("s1", rpm, wob, settings=SHORT, starts=2, seed=4,
                    on_point=lambda i, rec: calls.append((i, rec)))
    for i in range(2):
        r = T.tune("s1", rpm[i], wob[i], settings=SHORT, starts=2, seed=4)
        assert g["cost"][i] == r.cost and g["sss"][i] == r.sss and g["status"][i] == r.status
        assert {k: g["gains"][k][i] for k in r.gains} == r.gains
        assert g["evaluations"][i] == r.evaluations
    assert sorted(i for i, _ in calls) == [0, 1]
    assert all(rec["cost"] == g["cost"][i] for i, rec in calls)
    assert set(g) == {"gains", "cost", "sss", "status", "stick_fraction", "period_s",
                      "evaluations"}


def test_serpentine_order():
    rpm = np.array([40, 100, 160] * 2 + [40, 100])        # a 3 x 3 grid missing one point,
    wob = np.array([100] * 3 + [200] * 3 + [300] * 2)      # given row by row ...
    perm = np.array([4, 0, 7, 2, 5, 1, 6, 3])              # ... and shuffled
    order = T.serpentine_order(rpm[perm], wob[perm])
    visited = [(rpm[perm][i], wob[perm][i]) for i in order]
    assert visited == [(40, 100), (100, 100), (160, 100), (160, 200), (100, 200), (40, 200),
                       (40, 300), (100, 300)]


def test_warm_start_sweeps_the_serpentine_and_seeds_each_point():
    rpm = np.array([60.0, 120.0, 60.0, 120.0])
    wob = np.array([150.0, 150.0, 250.0, 250.0])
    calls = []
    g = T.tune_grid("s1", rpm, wob, settings=SHORT, starts=1, seed=2, warm_start=True,
                    on_point=lambda i, rec: calls.append((i, rec)),
                    options={"xtol": 1 / 64})
    assert [i for i, _ in calls] == [0, 1, 3, 2]
    # each point's optimum is at least as good as its predecessor's optimum used there
    order = [0, 1, 3, 2]
    s = get_strategy("s1")
    for prev, p in zip(order, order[1:]):
        c = cost_function("s1", rpm[p], wob[p])
        j_prev = c([0], c.unit([[g["gains"][k][prev] for k in s.gains]]))[0]
        assert g["cost"][p] <= j_prev
    # the first point of the sweep starts from the study's guess, like a cold start
    r0 = T.tune("s1", rpm[0], wob[0], settings=SHORT, starts=1, seed=2, options={"xtol": 1 / 64})
    assert g["cost"][0] == r0.cost


@pytest.mark.parametrize("warm", [True, False])
def test_tune_grid_resumes_from_done_records_exactly(warm):
    rpm = np.array([60.0, 120.0, 60.0, 120.0])
    wob = np.array([150.0, 150.0, 250.0, 250.0])
    kw = dict(settings=SHORT, starts=2, seed=5, warm_start=warm, options={"xtol": 1 / 64})
    records = []
    full = T.tune_grid("s1", rpm, wob, on_point=lambda i, rec: records.append((i, rec)), **kw)
    done = dict(records[:2])  # "interrupted" after two points
    again = []
    resumed = T.tune_grid("s1", rpm, wob, done=done, on_point=lambda i, rec: again.append(i),
                          **kw)
    assert sorted(again) == sorted(i for i, _ in records[2:])
    for k in ("cost", "sss", "status", "stick_fraction", "period_s"):
        np.testing.assert_array_equal(resumed[k], full[k])
    for g in ("kP", "kD"):
        np.testing.assert_array_equal(resumed["gains"][g], full["gains"][g])
    with pytest.raises(v.InputError, match="done: index 9"):
        T.tune_grid("s1", rpm, wob, done={9: records[0][1]}, **kw)


def test_bad_input():
    with pytest.raises(v.InputError, match="strategy"):
        T.tune("imposed", 100, 245)
    with pytest.raises(v.InputError, match="unknown tuning option 'speed'"):
        T.tune("s1", 100, 245, options={"speed": 1})
    with pytest.raises(v.InputError, match="starts"):
        T.tune("s1", 100, 245, starts=0)
    with pytest.raises(v.InputError, match="cutoff must be True or False"):
        T.tune("s1", 100, 245, options={"cutoff": 1})
    with pytest.raises(v.InputError, match="rpm"):
        T.tune("s1", -1, 245)
    with pytest.raises(v.InputError, match="unknown gain"):
        T.tune("s1", 100, 245, x0={"kW": 1})
    with pytest.raises(v.InputError, match="one entry per point"):
        T.tune_grid("s1", [1, 2], [3])


EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]


@pytest.mark.slow
def test_cli_tune_json_matches_the_api():
    args = ["tune", "--strategy", "s3", "--rpm", "100", "--wob", "245", "--starts", "2",
            "--seed", "3", "--duration", "40", "--json", "--workers", "2"]
    p = subprocess.run(CMD + args, capture_output=True, text=True, timeout=300,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert set(d) == {"strategy", "gains", "cost", "sss", "status", "evaluations", "bounds",
                      "wob_limit_mode"}
    # the study's bounds and reading unless --bounds / --wob-limit say otherwise
    assert d["bounds"] == {"kP": [0.0, 1e5], "kD": [0.0, 1e3], "kW": [0.0, 1e3]}
    assert d["wob_limit_mode"] == "saturate"
    r = T.tune("s3", 100, 245, starts=2, seed=3, settings=SHORT)
    assert d["strategy"] == "s3" and d["gains"] == r.gains and d["cost"] == r.cost
    assert d["sss"] == r.sss and d["status"] == r.status and d["evaluations"] == r.evaluations


@pytest.mark.slow
def test_cli_tune_text_and_bad_input():
    p = subprocess.run(CMD + ["tune", "--strategy", "s1", "--rpm", "100", "--wob", "245",
                              "--starts", "1", "--duration", "40"],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    assert "kP" in p.stdout and "N·m/rad" in p.stdout and "rad/s" in p.stdout
    for bad, needle in ((["--strategy", "imposed"], "strategy"), (["--starts", "0"], "starts"),
                        (["--init", "warm"], "init")):
        argv = ["tune", "--strategy", "s1", "--rpm", "100", "--wob", "245"] + bad
        p = subprocess.run(CMD + argv, capture_output=True, text=True, timeout=120,
                           stdin=subprocess.DEVNULL)
        assert p.returncode == 2 and p.stdout == "" and len(p.stderr.splitlines()) == 1
        assert needle in p.stderr and "Traceback" not in p.stderr


def test_starts_is_bounded():
    from stickslip.sweeps.tuning import MAX_STARTS, tune
    from stickslip.validation import InputError
    with pytest.raises(InputError, match="starts"):
        tune("s1", 60.0, 245.0, starts=MAX_STARTS + 1)


def test_cold_grid_reports_points_as_they_finish_with_unchanged_results(monkeypatch,
                                                                        case_counter):
    """A cold grid searches POINTS_AT_ONCE points at a time, the next joining as one
    finishes: points are reported (and a map checkpoints them) while most of the work is
    still to do. Each point's search is its own, so every result (gains, cost, evaluations)
    is the same as with all points searched at once."""
    rpm = np.tile([50.0, 90.0, 130.0, 170.0], 3)
    wob = np.repeat([120.0, 210.0, 300.0], 4)
    kw = dict(settings=SHORT, starts=3, seed=1, options={"xtol": 1 / 64})
    sims = case_counter  # the cases of each call of the engine's run
    monkeypatch.setattr(T, "POINTS_AT_ONCE", 3)
    marks = []
    g = T.tune_grid("s2", rpm, wob, on_point=lambda i, rec: marks.append(sum(sims)), **kw)
    share = np.array(marks) / sum(sims)  # share of the simulations run at each report
    print("simulations run at each report:", np.round(share, 2))
    assert np.sum(share <= 0.5) >= 4  # a third of the points kept by half-way
    monkeypatch.setattr(T, "POINTS_AT_ONCE", rpm.size)
    sims.clear()
    marks.clear()
    ref = T.tune_grid("s2", rpm, wob, on_point=lambda i, rec: marks.append(sum(sims)), **kw)
    for k in ("cost", "sss", "status", "stick_fraction", "period_s", "evaluations"):
        np.testing.assert_array_equal(g[k], ref[k])
    for name in ("kP", "kD", "kW"):
        np.testing.assert_array_equal(g["gains"][name], ref["gains"][name])
