"""Robust tuning (issue 13 item 4, docs/model.md §8.1): the objectives (mean, CVaR), the robust
cost against each sampled model run alone, the search (nominal limit, cutoff, determinism,
its purpose on S2 at a stick-slip point), P(stick-slip) for the comparison figure, bad input."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stickslip.core import simulation as S
from stickslip.core.metrics import summarize
from stickslip.sweeps import ensembles
from stickslip.sweeps import robust as R
from stickslip.sweeps import tuning as T
from stickslip.models import uncertainty as U
from stickslip import validation as v
from stickslip.control.controllers import get_strategy
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, run_batch

#: a shorter horizon where the property tested does not depend on it (as tests/test_tuning.py)
SHORT = SimSettings(duration=40.0)
TABLE = {"bit_rock.b0": {"dist": "normal", "mean": 5671.0, "std": 500.0, "low": 1000.0},
         "string.damping_ratio": {"dist": "uniform", "low": 0.15, "high": 0.35}}
NOMINAL = Parameters()
UNC = U.from_dict(TABLE, NOMINAL)


def _ru_cvar(J, alpha):
    """CVaR by its Rockafellar-Uryasev definition, min over t of t + E[(J - t)+] / (1 - a);
    the objective is convex piecewise linear in t with its kinks at the samples, so the
    minimum is at one of them."""
    J = np.asarray(J, float)
    return min(t + np.maximum(J - t, 0.0).sum() / ((1.0 - alpha) * J.size) for t in J)


def test_cvar_is_the_rockafellar_uryasev_minimum_and_bounds_the_mean():
    rng = np.random.default_rng(0)
    for n in (1, 2, 5, 8, 13):
        for _ in range(20):
            J = rng.lognormal(size=n)
            for alpha in (0.1, 0.5, 0.77, 0.9, 0.99):
                c = R.cvar(J, alpha)
                assert c == pytest.approx(_ru_cvar(J, alpha), rel=1e-12)
                assert c >= J.mean() * (1 - 1e-15)
            assert R.cvar(J, 0.0) == pytest.approx(J.mean(), rel=1e-15)
            assert R.cvar(J, 1e-9) == pytest.approx(J.mean(), rel=1e-8)
            assert R.cvar(J, 1.0 - 0.5 / n) == J.max()  # (1 - a) N <= 1: the worst sample
    # along an axis: candidates x samples
    J = rng.lognormal(size=(4, 6))
    np.testing.assert_allclose(R.cvar(J, 0.7, axis=1), [_ru_cvar(r, 0.7) for r in J], rtol=1e-12)


def test_a_failed_sample_costs_the_candidate_the_penalty():
    J = np.array([[0.1, 0.2, T.PENALTY], [0.1, 0.2, 0.3]])
    for obj in ("mean", "cvar:0.5"):
        j = R.parse_objective(obj).reduce(J, axis=1)
        assert j[0] == T.PENALTY and j[1] < 1


def test_a_diverged_sample_run_makes_the_robust_cost_the_penalty(monkeypatch):
    models = R.draw_models(NOMINAL, UNC, 3, seed=2)
    real = S.run_cases

    def diverging(cases, settings, **kw):  # sample 1 of candidate 0 (case 1 * 2 + 0) diverges
        out, st, metrics = real(cases, settings, **kw)
        for k in out:
            out[k][2] = np.nan
        st[2] = "diverged"
        return out, st, summarize(out, st, cases.w_ref, settings)

    monkeypatch.setattr(ensembles, "run_cases", diverging)
    c = R.RobustCost(get_strategy("s3"), [100.0], [245.0], models=models, objective="mean",
                     params=NOMINAL, settings=SHORT, init="rest")
    U2 = [[0.1, 0.1, 0.0], [0.5, 0.5, 0.1]]
    j = c([0, 0], U2)
    assert j[0] == T.PENALTY and np.isfinite(j[1]) and j[1] < 100
    rec = c.record(0, U2[0])
    assert rec["status"] == "failed" and rec["sample_costs"][1] == T.PENALTY
    assert np.all(rec["sample_costs"][[0, 2]] < 100)


@pytest.mark.parametrize("strategy", ["s2", "s3"])
def test_robust_cost_of_given_gains_is_each_sample_model_run_alone_then_reduced(strategy):
    """At 60 RPM, 245 kN with the study's guess every sample stick-slips (SSS 1.6-2.0)."""
    s = get_strategy(strategy)
    gains = {"kP": 1e4, "kD": 100.0, "kW": 0.0}
    models = R.draw_models(NOMINAL, UNC, 5, seed=2)
    alone, sss = [], []
    for m in models:
        b = run_batch(60.0, 245.0, control=s.law(gains), params=m, settings=SHORT)
        j = b.metrics["rms_top_error"] + (b.metrics["bit_range"] if s.cost_has_bit_range else 0)
        alone.append(j[0])
        sss.append(b.metrics["sss"][0])
    alone = np.array(alone)
    assert min(sss) > 1.0 and np.ptp(alone) > 0.01 * alone.mean()  # stick-slip, distinct
    ordered = np.sort(alone)[::-1]
    expect = {"mean": alone.mean(),
              "cvar:0.7": (ordered[0] + 0.5 * ordered[1]) / 1.5,  # (1 - 0.7) * 5 = 1.5
              "cvar:0.9": ordered[0]}                             # 0.5 <= 1: the worst
    for obj, x in expect.items():
        j, per = R.robust_cost(strategy, 60.0, 245.0, gains, models=models, objective=obj,
                               settings=SHORT)
        np.testing.assert_array_equal(per, alone)  # the same rows as each model alone
        assert j == pytest.approx(x, rel=1e-14)
    assert expect["cvar:0.9"] >= expect["cvar:0.7"] >= expect["mean"]


@pytest.mark.parametrize("strategy", ["s2", "s3"])
def test_one_sample_of_a_vanishing_spread_gives_the_nominal_search(strategy):
    """b0 spread over 1e-12 of its value: the same decisions, the same J to ~1e-13
    (measured 2e-14 for J, 2e-13 along the history)."""
    tiny = U.from_dict({"bit_rock.b0": {"dist": "uniform", "low": 5671.0,
                                        "high": 5671.0 * (1 + 1e-12)}}, NOMINAL)
    kw = dict(settings=SHORT, starts=3, seed=1)
    a = T.tune(strategy, 60, 245, **kw)
    b = T.tune(strategy, 60, 245, samples=1, uncertainty=tiny, **kw)
    assert b.gains == a.gains and b.status == a.status
    assert b.cost == pytest.approx(a.cost, rel=1e-12)
    assert b.nominal_cost == a.cost  # the nominal model's run of the same gains
    np.testing.assert_allclose(b.history, a.history, rtol=1e-12)
    assert b.evaluations == a.evaluations + 1  # the same candidates, plus the nominal run
    assert b.objective == "mean" and b.samples == 1 and b.sampling == "mc"


@pytest.mark.slow
def test_robust_gains_beat_the_nominal_gains_on_the_samples():
    """S2 at 60 RPM, 245 kN (the study's horizon): the nominal optimum kP ~ 4.0e4 sits at
    the edge of its steady basin and stick-slips on some of 8 samples; the robust search
    moves to kP ~ 2.7e4. Measured: mean cost over the samples 0.03339 (robust gains) vs
    0.04340 (nominal gains); nominal-model cost 0.03302 vs 0.03153 (README's numbers)."""
    example = Path(__file__).resolve().parents[1] / "examples" / "uncertain.toml"
    assert U.from_toml(example) == UNC and Parameters.from_toml(example) == NOMINAL
    kw = dict(starts=8, seed=0)
    nominal = T.tune("s2", 60, 245, **kw)
    robust = T.tune("s2", 60, 245, samples=8, uncertainty=UNC, **kw)
    models = R.draw_models(NOMINAL, UNC, 8, seed=0)
    j_nom, per_nom = R.robust_cost("s2", 60, 245, nominal.gains, models=models)
    assert robust.cost < 0.8 * j_nom   # each optimiser wins on its own objective
    assert nominal.cost <= robust.nominal_cost
    assert robust.cost == pytest.approx(0.03339, abs=5e-5)
    assert j_nom == pytest.approx(0.04340, abs=5e-5)
    np.testing.assert_allclose(np.mean(robust.sample_costs), robust.cost, rtol=1e-14)
    # the nominal gains stick-slip on some samples: their J is ~1.6x the others'
    assert per_nom.max() > 1.5 * per_nom.min()
    # the tail objective: CVaR_0.9 of 8 samples is the worst one (measured 0.03389 robust,
    # 0.05240 for the nominal gains)
    tail = T.tune("s2", 60, 245, samples=8, uncertainty=UNC, objective="cvar:0.9", **kw)
    assert tail.cost == pytest.approx(0.03389, abs=5e-5) and tail.cost == max(tail.sample_costs)
    assert R.cvar(per_nom, 0.9) == pytest.approx(0.05240, abs=5e-5)


@pytest.mark.parametrize("objective", ["mean", "cvar:0.9"])
def test_robust_search_with_the_cutoff_equals_the_search_without_it(objective):
    kw = dict(starts=3, seed=5, samples=6, uncertainty=UNC, objective=objective)
    a = T.tune("s2", 60, 245, options={"cutoff": False}, **kw)
    b = T.tune("s2", 60, 245, **kw)
    assert a.gains == b.gains and a.cost == b.cost and a.history == b.history
    assert a.sample_costs == b.sample_costs and a.sss == b.sss


def test_cutoff_stops_sample_runs_only_past_the_candidates_bound():
    """cvar:0.9 of 6 samples: factor 1, a sample run stops once its own bound passes the
    cutoff; the robust bound returned is above the cutoff and below the exact cost."""
    models = R.draw_models(NOMINAL, UNC, 6, seed=0)
    mk = lambda: R.RobustCost(get_strategy("s2"), [60.0], [245.0], models=models,  # noqa
                              objective="cvar:0.9", params=NOMINAL, settings=SHORT,
                              init="rest")
    u = [[0.1, 0.1, 0.0]]
    exact = mk()([0], u)[0]
    c = mk()
    lb = c([0], u, cutoff=[0.5 * exact])[0]
    assert c.record(0, u[0])["status"] == "exceeded" and 0.5 * exact < lb <= exact
    assert mk()([0], u, cutoff=[1.0001 * exact])[0] == exact


def test_robust_tune_is_the_same_for_any_worker_count_or_executor():
    kw = dict(settings=SHORT, starts=3, seed=11, samples=4, uncertainty=UNC,
              objective="cvar:0.6", sampling="lhs")
    a = T.tune("s2", 60, 245, workers=1, **kw)
    b = T.tune("s2", 60, 245, workers=2, **kw)
    assert a.to_dict() == b.to_dict()
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as ex:
        c = T.tune("s2", 60, 245, executor=ex, **kw)
    assert c.to_dict() == a.to_dict()
    d = a.to_dict()
    assert d["objective"] == "cvar:0.6" and d["samples"] == 4 and d["sampling"] == "lhs"


def test_stick_slip_maps_count_the_samples_that_stick_slip():
    models = R.draw_models(NOMINAL, UNC, 4, seed=3)
    gains = {"kP": 4e4, "kD": 1000.0, "kW": 1000.0}
    rpm, wob = np.array([50.0, 60.0]), np.array([200.0, 280.0])
    p, lo, hi = R.stick_slip_maps("s2", {"g": gains}, rpm, wob, models=models,
                                  settings=SHORT)["g"]
    law = get_strategy("s2").law(gains)
    for i, w in enumerate(wob):
        for j, r in enumerate(rpm):
            sss = [run_batch(r, w, control=law, params=m, settings=SHORT).metrics["sss"][0]
                   for m in models]
            assert p[i, j] == np.mean(np.array(sss) >= SHORT.stable_tol)
    assert 0 < p.mean() < 1 and np.all(lo <= p) and np.all(p <= hi)


def test_bad_input():
    kw = dict(settings=SHORT, starts=1)
    for bad, needle in ((dict(samples=0, uncertainty=UNC), "samples"),
                        (dict(samples=2), r"\[uncertainty\]"),
                        (dict(objective="mean"), "objective needs samples"),
                        (dict(sampling="lhs"), "sampling needs samples"),
                        (dict(samples=2, uncertainty=UNC, sampling="grid"), "sampling"),
                        (dict(samples=2, uncertainty=UNC, objective="max"), "objective"),
                        (dict(samples=2, uncertainty=UNC, objective="cvar:1"), "objective"),
                        (dict(samples=2, uncertainty=UNC, objective="cvar:0"), "objective"),
                        (dict(samples=2, uncertainty=UNC, objective="cvar:x"), "objective"),
                        (dict(samples=2, uncertainty=TABLE), "uncertainty"),
                        (dict(samples=10 ** 12, uncertainty=UNC), "samples: robust tuning")):
        with pytest.raises(v.InputError, match=needle):
            T.tune("s1", 100, 245, **kw, **bad)
    with pytest.raises(v.InputError, match="tuning rule"):
        T.tune("softtorque", 100, 245, samples=2, uncertainty=UNC, **kw)


EXE = shutil.which("stickslip", path=str(Path(sys.executable).parent))
CMD = [EXE] if EXE else [sys.executable, "-m", "stickslip.cli"]


def _config(tmp_path, uncertainty=True):
    p = tmp_path / ("u.toml" if uncertainty else "plain.toml")
    text = "[bit_rock]\nb0 = 5671.0\n"
    if uncertainty:
        text += ('[uncertainty]\n"bit_rock.b0" = { dist = "normal", mean = 5671.0, '
                 'std = 500.0, low = 1000.0 }\n"string.damping_ratio" = { dist = "uniform", '
                 'low = 0.15, high = 0.35 }\n')
    p.write_text(text)
    return p


def _cli(args):
    return subprocess.run(CMD + args, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


@pytest.mark.slow
def test_cli_robust_tune_json_and_figure_match_the_api(tmp_path):
    cfg, png = _config(tmp_path), tmp_path / "cmp.png"
    p = _cli(["tune", "--strategy", "s2", "--rpm", "60", "--wob", "245", "--starts", "2",
              "--seed", "3", "--duration", "40", "--samples", "3", "--objective", "cvar:0.5",
              "--config", str(cfg), "--json", "--plot-compare", str(png),
              "--compare-rpm", "50:60:2", "--compare-wob", "200:280:2"])
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    unc = U.from_toml(cfg)
    r = T.tune("s2", 60, 245, starts=2, seed=3, settings=SHORT, samples=3, uncertainty=unc,
               objective="cvar:0.5")
    assert d["gains"] == r.gains and d["cost"] == r.cost and d["nominal_cost"] == r.nominal_cost
    assert d["sample_costs"] == r.sample_costs and d["sss"] == r.sss
    assert (d["objective"], d["samples"], d["sampling"], d["seed"]) == ("cvar:0.5", 3, "mc", 3)
    n = T.tune("s2", 60, 245, starts=2, seed=3, settings=SHORT)
    cmp = d["compare"]
    assert cmp["nominal_gains"]["gains"] == n.gains and cmp["nominal_gains"]["cost"] == n.cost
    models = R.draw_models(Parameters.from_toml(cfg), unc, 3, seed=3)
    maps = R.stick_slip_maps("s2", {"n": n.gains, "r": r.gains}, [50, 60], [200, 280],
                             models=models, settings=SHORT)
    assert cmp["probability_nominal"] == maps["n"][0].tolist()
    assert cmp["probability_robust"] == maps["r"][0].tolist()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cmp.png", "u.toml"]


@pytest.mark.slow
def test_cli_robust_tune_bad_input(tmp_path):
    cfg, plain = _config(tmp_path), _config(tmp_path, uncertainty=False)
    base = ["tune", "--strategy", "s1", "--rpm", "100", "--wob", "245"]
    for bad, needle in ((["--samples", "0", "--config", str(cfg)], "samples"),
                        (["--samples", "2", "--config", str(cfg), "--objective", "cvar:1.5"],
                         "objective"),
                        (["--samples", "2", "--config", str(cfg), "--objective", "median"],
                         "objective"),
                        (["--samples", "2", "--config", str(plain)], "[uncertainty]"),
                        (["--samples", "2"], "[uncertainty]"),
                        (["--objective", "mean"], "--objective needs --samples"),
                        (["--sampling", "lhs"], "--sampling needs --samples"),
                        (["--plot-compare", str(tmp_path / "x.png")], "needs --samples"),
                        (["--samples", "2", "--config", str(cfg), "--plot-compare",
                          str(tmp_path / "x.jpg")], "--plot-compare"),
                        (["--samples", "2", "--config", str(cfg), "--compare-rpm", "1:2:2"],
                         "--plot-compare")):
        p = _cli(base + bad)
        assert p.returncode == 2 and p.stdout == "" and len(p.stderr.splitlines()) == 1, p.stderr
        assert needle in p.stderr and "Traceback" not in p.stderr
    p = _cli(["tune", "--strategy", "softtorque", "--rpm", "100", "--wob", "245",
              "--samples", "2", "--config", str(cfg)])
    assert p.returncode == 2 and "tuning rule" in p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["plain.toml", "u.toml"]
